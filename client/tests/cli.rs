//! `planner-client` without a service: input is checked before connecting, and a missing
//! service is its own exit code. (With a service: `tests/tests/service.rs`.) This file also
//! makes `cargo test --workspace` build the `planner-client` binary (Cargo builds a package's
//! binaries only when it has integration tests), which the `tests` crate's cross-process
//! tests start.

use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_planner-client")).args(args).output().unwrap()
}

fn nobody() -> String {
    format!("t-client-cli-nobody-{}", std::process::id())
}

#[test]
fn bad_input_is_refused_before_connecting() {
    let s = nobody();
    // Exit 1 (bad input), not 2 (no service): the scenario and budget are checked first.
    let o = run(&["plan", "--service", &s, "--scenario", "no_such_family"]);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let o = run(&["plan", "--service", &s, "--scenario", "cut_in", "--budget-ms=-3"]);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("--budget-ms -3 must be positive"), "{o:?}");
    // A usage error is bad input too (clap's default would be 2, "no service").
    let o = run(&["plan", "--service", &s, "--scenario", "cut_in", "--no-such-flag"]);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    assert_eq!(run(&["--help"]).status.code(), Some(0));
    let missing = std::env::temp_dir().join(format!("no-such-weights-{}.json", std::process::id()));
    let o = run(&["push", "--service", &s, "--weights", missing.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("no-such-weights"), "{o:?}");
}

#[test]
fn a_missing_service_is_exit_2() {
    let s = nobody();
    for args in [vec!["plan", "--service", &s, "--scenario", "cut_in"], vec!["weights", "--service", &s]] {
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {o:?}");
        assert!(o.stdout.is_empty(), "nothing printed as a result: {o:?}");
    }
}
