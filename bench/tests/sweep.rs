//! A killed bench's directories are removed by the next run; a running bench's are not.

use bench::latency::{run_dir, sweep_stale_runs};

#[test]
fn the_sweep_removes_the_directories_of_benches_that_are_gone_and_only_those() {
    let base = std::env::temp_dir().join(format!("sweep-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    // A pid that was certainly in use and is now gone: a child that has exited and been reaped.
    let mut child = std::process::Command::new("true").spawn().unwrap();
    let dead = child.id();
    child.wait().unwrap();
    let alive = std::process::id();
    // pid 1 runs as long as the machine does: another bench's, still running.
    let others = [dead, alive, 1];
    for pid in others {
        let d = run_dir(&base, pid).join("bench-row-paper").join("log");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("segment-0"), b"records").unwrap();
    }
    std::fs::create_dir_all(base.join("unrelated.7")).unwrap();

    let removed = sweep_stale_runs(&base);

    assert_eq!(removed, vec![run_dir(&base, dead)]);
    assert!(!run_dir(&base, dead).exists());
    assert!(run_dir(&base, alive).join("bench-row-paper/log/segment-0").exists());
    assert!(run_dir(&base, 1).exists());
    assert!(base.join("unrelated.7").exists());
    std::fs::remove_dir_all(&base).unwrap();
}
