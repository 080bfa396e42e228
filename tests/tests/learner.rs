//! The product's two processes together: `planner-service` logging the drives that
//! `planner-client replay` sends through it (shadow mode, train-split files), and
//! `planner-learner follow` training on that log and pushing gated versions into the service.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tests::{Scratch, Service, bin, unique};

/// `planner-learner follow` on `dir`'s log and checkpoint, for `rounds` rounds (0: until
/// killed), its log to `err`.
fn spawn_follow(name: &str, dir: &Path, rounds: &str, extra: &[&str], err: &Path) -> std::process::Child {
    Command::new(bin("planner-learner"))
        .args(["follow", "--service", name, "--min-batch", "8", "--rounds", rounds])
        .arg("--logs")
        .arg(dir.join("log"))
        .arg("--checkpoint")
        .arg(dir.join("follow.json"))
        .arg("--validate")
        .arg(scenarios::ngsim_dir())
        .args(extra)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(err).unwrap())
        .spawn()
        .unwrap()
}

/// One round of `planner-learner follow` (it waits for demonstrations: killed after 10 min).
fn follow(name: &str, dir: &Path, extra: &[&str]) -> (bool, String) {
    let err = dir.join(format!("follow-{}.err", extra.len()));
    let mut child = spawn_follow(name, dir, "1", extra, &err);
    let deadline = Instant::now() + Duration::from_secs(600);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break Some(s);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let text = std::fs::read_to_string(&err).unwrap_or_default();
    (status.is_some_and(|s| s.success()), text)
}

/// A service under `name` logging into `dir/log`, persisting into `dir/state`.
fn logging_service(name: &str, dir: &Path) -> Service {
    let (state, log) = (dir.join("state"), dir.join("log"));
    Service::start(
        name,
        &["--state-dir", state.to_str().unwrap(), "--log-dir", log.to_str().unwrap()],
        &dir.join("stderr"),
    )
}

/// The size of the first round a follow log reports (`gate: … (N demonstrations): …`).
fn batch_size(log: &str) -> usize {
    let at = log.find(" demonstrations): ").unwrap();
    log[..at].rsplit('(').next().unwrap().parse().unwrap()
}

fn replay(name: &str, file: &str) {
    let out = Command::new(bin("planner-client"))
        .args(["replay", "--service", name, "--budget-ms", "100", "--scenario"])
        .arg(scenarios::ngsim_dir().join(file))
        .output()
        .unwrap();
    // Misses are allowed (a slow machine); the log holds every request either way.
    assert!(matches!(out.status.code(), Some(0 | 3)), "{out:?}");
}

fn version(name: &str) -> String {
    let out = Command::new(bin("planner-client")).args(["weights", "--service", name]).output().unwrap();
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A round on replayed human driving is pushed once the gate finds it no worse, and the service
/// plans with it; a round whose steps are far too long (a wrecked candidate) is refused, and
/// the service keeps the version it had; the second learner run resumes from the first's
/// checkpoint (it does not train on the first file's drives again).
#[test]
fn follow_pushes_gated_versions_into_the_running_service() {
    let name = unique("follow");
    let dir = Scratch::new(&name);
    let _svc = logging_service(&name, &dir.0);
    assert!(version(&name).starts_with("version 0"), "{}", version(&name));
    replay(&name, "USA_US101-3_1_T-1.xml.gz");
    let (ok, first) = follow(&name, &dir.0, &[]);
    assert!(ok, "{first}");
    assert!(first.contains("gate: accepted"), "{first}");
    assert!(first.contains("the service took v1"), "{first}");
    assert!(version(&name).starts_with("version 1"), "{}", version(&name));
    // The service plans with it.
    let out = Command::new(bin("planner-client"))
        .args(["plan", "--service", &name, "--scenario", "cut_in", "--json"])
        .output()
        .unwrap();
    let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(plan["weights_version"], 1, "{plan}");

    replay(&name, "USA_US101-6_1_T-1.xml.gz");
    let (ok, text) = follow(&name, &dir.0, &["--rate", "40"]);
    assert!(ok, "{text}");
    assert!(text.contains("gate: refused"), "{text}");
    assert!(version(&name).starts_with("version 1"), "{}", version(&name));
    let ck: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.0.join("follow.json")).unwrap()).unwrap();
    assert_eq!(ck["rounds"], 2, "{ck}");
    assert_eq!(ck["pushed"], serde_json::json!([1]), "{ck}");
    // Each demonstration once: the second round trained on the second file's drives alone.
    let rounds: Vec<usize> = [first.as_str(), text.as_str()].iter().map(|t| batch_size(t)).collect();
    assert_eq!(ck["used"].as_array().unwrap().len(), rounds[0] + rounds[1], "{rounds:?}");
}

/// The service goes away while the learner has demonstrations waiting, and comes back: the
/// learner keeps them, reconnects and pushes into the restarted service, which plans with the
/// version it took.
#[test]
fn follow_outlives_a_service_restart() {
    let name = unique("follow-restart");
    let dir = Scratch::new(&name);
    let mut svc = logging_service(&name, &dir.0);
    replay(&name, "USA_US101-3_1_T-1.xml.gz");
    assert!(svc.terminate().success());
    // The learner starts while nothing serves `name`: it reads the log and waits for the service.
    let learner = {
        let (name, path) = (name.clone(), dir.0.clone());
        std::thread::spawn(move || follow(&name, &path, &["--poll-ms", "200"]))
    };
    let err = dir.0.join("follow-2.err");
    let deadline = Instant::now() + Duration::from_secs(300);
    let gone = |t: &str| t.contains("not there") || t.contains("reconnecting");
    while !gone(&std::fs::read_to_string(&err).unwrap_or_default()) {
        assert!(Instant::now() < deadline, "the learner never said the service was gone");
        std::thread::sleep(Duration::from_millis(100));
    }
    svc.restart();
    let (ok, text) = learner.join().unwrap();
    assert!(ok, "{text}");
    let took = text.find("the service took v1");
    assert!(took.is_some_and(|at| gone(&text[..at])), "found the service gone, then pushed: {text}");
    let out = Command::new(bin("planner-client"))
        .args(["plan", "--service", &name, "--scenario", "cut_in", "--json", "--budget-ms", "5000"])
        .output()
        .unwrap();
    let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(plan["weights_version"], 1, "{plan}");
}

/// The learner killed with SIGKILL after a round (while it waits for more drives) and started
/// again once new drives are logged: it resumes from its checkpoint (written atomically after
/// each round), trains on the new drives only, and every demonstration is used once.
#[test]
fn follow_killed_after_a_round_resumes_from_its_checkpoint() {
    let name = unique("follow-kill");
    let dir = Scratch::new(&name);
    let _svc = logging_service(&name, &dir.0);
    replay(&name, "USA_US101-3_1_T-1.xml.gz");
    // Until signalled (--rounds 0): killed below.
    let err = dir.0.join("follow-killed.err");
    let checkpoint = dir.0.join("follow.json");
    let mut child = spawn_follow(&name, &dir.0, "0", &["--poll-ms", "200"], &err);
    let read_ck =
        || -> Option<serde_json::Value> { serde_json::from_str(&std::fs::read_to_string(&checkpoint).ok()?).ok() };
    let deadline = Instant::now() + Duration::from_secs(300);
    let ck = loop {
        if let Some(ck) = read_ck().filter(|c| c["rounds"] == 1) {
            break ck;
        }
        assert!(Instant::now() < deadline, "no round in 5 min: {}", std::fs::read_to_string(&err).unwrap_or_default());
        assert!(child.try_wait().unwrap().is_none(), "the learner exited");
        std::thread::sleep(Duration::from_millis(100));
    };
    let _ = child.kill();
    let _ = child.wait();
    let used_before = ck["used"].as_array().unwrap().len();
    assert_eq!(used_before, batch_size(&std::fs::read_to_string(&err).unwrap()));

    replay(&name, "USA_US101-6_1_T-1.xml.gz");
    let (ok, text) = follow(&name, &dir.0, &["--poll-ms", "200"]);
    assert!(ok, "{text}");
    assert!(text.contains(&format!("resuming: {used_before} demonstrations used, 1 rounds")), "{text}");
    let ck2 = read_ck().unwrap();
    assert_eq!(ck2["rounds"], 2, "{ck2}");
    // Each demonstration once: the first file's, then the second's alone.
    assert_eq!(ck2["used"].as_array().unwrap().len(), used_before + batch_size(&text), "{text}");
}
