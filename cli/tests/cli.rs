//! The `planner` command as a user runs it: the demo (the README's main command, on a small
//! sample), planning one episode by name, and clear errors for what it cannot do.

use std::path::PathBuf;
use std::process::{Command, Output};

fn planner(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_planner")).args(args).output().unwrap()
}

fn text(o: &Output) -> (String, String) {
    (String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned())
}

fn ngsim(file: &str) -> String {
    scenarios::ngsim_dir().join(file).to_string_lossy().into_owned()
}

/// A fresh directory for one test's pictures, removed afterwards.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("planner-cli-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        Scratch(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn the_demo_plans_every_family_through_the_service_and_draws_each() {
    let out = Scratch::new("demo");
    // A budget no cycle comes near on any machine: this test checks that the service's plans
    // are this process's, bit for bit; what a budget cuts is tested with the deadlines. At the
    // demo's 50 ms a slow host cut one.
    let o = planner(&[
        "demo",
        "--budget-ms",
        "5000",
        "--ngsim-files",
        "1",
        "--learn",
        "64",
        "--learn-epochs",
        "1",
        "--out",
        out.0.to_str().unwrap(),
    ]);
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "{stderr}\n{stdout}");
    for family in scenarios::synthetic::FAMILIES {
        assert!(stdout.lines().any(|l| l.starts_with(&format!("{family}/0"))), "no row for {family}:\n{stdout}");
    }
    // Ten families plus two NGSIM episodes, each a row, a picture and a log record.
    let episodes = scenarios::synthetic::FAMILIES.len() + 2;
    let rows: Vec<&str> = stdout.lines().filter(|l| l.contains("/0 ") || l.starts_with("USA_")).collect();
    assert_eq!(rows.len(), episodes, "{stdout}");
    let svgs = std::fs::read_dir(&out.0)
        .unwrap()
        .filter(|e| e.as_ref().is_ok_and(|e| e.path().extension().is_some_and(|x| x == "svg")))
        .count();
    assert_eq!(svgs, episodes, "{stdout}");
    // The weights were swapped once, halfway: rows before say v0, after v1.
    let swap = stdout.lines().position(|l| l.starts_with("-- weights v1 pushed")).expect("no swap");
    let versions: Vec<bool> = stdout
        .lines()
        .enumerate()
        .filter(|(_, l)| l.contains("/0 ") || l.starts_with("USA_"))
        .map(|(i, l)| (i > swap) == l.contains(" v1 "))
        .collect();
    assert!(versions.iter().all(|&ok| ok), "a row's version does not match its side of the swap:\n{stdout}");
    // Every row's plan equal to this process's plan, and the service stopped cleanly.
    assert!(rows.iter().all(|r| r.trim_end().ends_with("yes")), "{stdout}");
    assert!(stdout.contains(&format!("{episodes} plans, 0 without a plan; {episodes} equal bit for bit")), "{stdout}");
    assert!(stdout.contains("service stopped with SIGTERM: exit status: 0"), "{stdout}");
    // The learning step: weights learned from 64 episodes pushed, a test drive planned with them
    // by the service as in this process, the test split before and after.
    assert!(stdout.contains("-- learned weights v2 pushed into the running service"), "{stdout}");
    assert!(
        stdout.lines().any(|l| l.starts_with("-- the service planned test drive")
            && l.contains("with v2: ")
            && (l.ends_with("the same plan as in this process") || l.ends_with("cut by the budget"))),
        "{stdout}"
    );
    for stage in ["B", "B+J"] {
        assert!(
            stdout.lines().any(|l| l.starts_with(&format!("{stage} before: the service's weights (v1)"))),
            "{stdout}"
        );
        assert!(stdout.lines().any(|l| l.starts_with(&format!("{stage} after: learned"))), "{stdout}");
    }
    assert!(stdout.contains("the service plans with v2"), "{stdout}");
    let log =
        service::log::LogReader::new(&out.0.join("service").join("log"), Default::default()).read_to_end().unwrap();
    assert_eq!(log.len(), episodes + 1, "every request logged, the learning step's too");
}

#[test]
fn the_demo_takes_as_many_episodes_per_file_as_asked_and_can_skip_pictures() {
    let out = Scratch::new("demo-per-file");
    let file = scenarios::ngsim_files().into_iter().next().unwrap();
    let all = scenarios::commonroad::load(&file).unwrap().len();
    for (per_file, rows) in [("3", 3.min(all)), ("0", all)] {
        let o = planner(&[
            "demo",
            "--in-process",
            "--ngsim-files",
            "1",
            "--per-file",
            per_file,
            "--no-pictures",
            "--out",
            out.0.to_str().unwrap(),
        ]);
        let (stdout, stderr) = text(&o);
        assert!(o.status.success(), "{stderr}");
        let ngsim_rows = stdout.lines().filter(|l| l.starts_with("USA_")).count();
        assert_eq!(ngsim_rows, rows, "--per-file {per_file}:\n{stdout}");
        // The summary's L2 column has the NGSIM medians.
        assert!(stdout.lines().any(|l| l.starts_with("ngsim ") && l.contains(" → ")), "{stdout}");
    }
    assert!(!out.0.exists(), "--no-pictures wrote pictures");
}

#[test]
fn an_episode_is_found_by_index_or_by_vehicle() {
    let file = ngsim("USA_US101-20_1_T-1.xml.gz");
    let by_index = text(&planner(&["plan", "--scenario", &file, "--episode", "16"])).0;
    let name = by_index.lines().next().unwrap().split_whitespace().last().unwrap().to_string();
    // The demo's name (`vehicle-ID@10`), the vehicle alone (`vehicle-ID`), its id.
    let full = name.rsplit('/').next().unwrap();
    let vehicle = full.split('@').next().unwrap();
    let id = vehicle.strip_prefix("vehicle-").unwrap();
    for args in [["--episode", full], ["--episode", vehicle], ["--vehicle", id]] {
        let o = planner(&["plan", "--scenario", &file, args[0], args[1]]);
        assert!(o.status.success());
        assert_eq!(text(&o).0.lines().next(), by_index.lines().next(), "{args:?}");
    }
}

#[test]
fn what_cannot_be_planned_is_an_error_with_a_reason() {
    let file = ngsim("USA_US101-20_1_T-1.xml.gz");
    let weights = Scratch::new("weights");
    std::fs::create_dir_all(&weights.0).unwrap();
    // A complete, valid file with one weight made negative: only the negativity check can
    // refuse it. And the same file without its version: only the missing field can.
    let valid = planner(&["weights"]);
    assert!(valid.status.success());
    let valid = text(&valid).0;
    assert!(valid.contains("\"jerk\": 10.0"), "{valid}");
    let negative = weights.0.join("negative.json");
    std::fs::write(&negative, valid.replace("\"jerk\": 10.0", "\"jerk\": -1.0")).unwrap();
    let unversioned = weights.0.join("unversioned.json");
    let without: String = valid.lines().filter(|l| !l.contains("\"version\"")).collect::<Vec<_>>().join("\n");
    assert_ne!(without, valid);
    std::fs::write(&unversioned, without).unwrap();
    let cases: [(Vec<&str>, &str); 6] = [
        (vec!["plan", "--scenario", "no_such_family"], "neither a built-in family"),
        (vec!["plan", "--scenario", &file, "--episode", "9999"], "out of range"),
        (vec!["plan", "--scenario", &file, "--episode", "vehicle-0"], "no episode for vehicle-0"),
        (vec!["plan", "--scenario", &file, "--episode", "abc"], "an index below"),
        (
            vec!["plan", "--scenario", "lead_vehicle", "--weights", negative.to_str().unwrap()],
            "(jerk) = -1 must be finite and non-negative",
        ),
        (
            vec!["plan", "--scenario", "lead_vehicle", "--weights", unversioned.to_str().unwrap()],
            "`version` is missing",
        ),
    ];
    for (args, why) in cases {
        let o = planner(&args);
        let (_, stderr) = text(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains("error:") && stderr.contains(why), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

/// `plan --json` prints one JSON object: the plan that the text report describes, its total the
/// weighted sum of the sub-costs it lists (the hand-set weights are one value per sub-cost).
#[test]
fn plan_prints_the_plan_as_json() {
    let o = planner(&["plan", "--scenario", "overtake_slow", "--json"]);
    assert!(o.status.success(), "{}", text(&o).1);
    let plan: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let report = text(&planner(&["plan", "--scenario", "overtake_slow"])).0;
    let behaviour = plan["behaviour"].as_str().unwrap();
    assert!(report.lines().any(|l| l.starts_with("behaviour") && l.contains(behaviour)), "{behaviour}:\n{report}");
    assert_eq!(plan["status"], "ok");
    assert_eq!(plan["layout_version"], ipc_types::LAYOUT_VERSION);
    assert_eq!(plan["trajectory"].as_array().unwrap().len(), 101);
    let weights: serde_json::Value = serde_json::from_slice(&planner(&["weights"]).stdout).unwrap();
    let sub_costs = plan["sub_costs"].as_object().unwrap();
    assert_eq!(sub_costs.len(), 30);
    let total: f64 = sub_costs.iter().map(|(k, v)| v.as_f64().unwrap() * weights["weights"][k].as_f64().unwrap()).sum();
    let printed = plan["total_cost"].as_f64().unwrap();
    assert!((total - printed).abs() <= 1e-9 * printed.abs(), "{total} vs {printed}");
    assert!(printed <= plan["coarse_cost"].as_f64().unwrap());
    for key in ["weights_version", "refinement", "timings", "candidates", "candidates_costed"] {
        assert!(plan.get(key).is_some(), "{key}");
    }
}
