//! The real `planner-service` binary with real clients, each test under its own service name and
//! scratch directories.

use std::collections::BTreeSet;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread;
use std::time::Duration;

use client::{ClientError, PlannerClient, WeightsClient};
use ipc_types::{PlanStatus, SubCost};
use planner::{Planner, PlannerConfig, RefineConfig, Weights};
use scenarios::{commonroad, synthetic};
use service::log::{LogReader, Position, segments};
use tests::{Scratch, Service, bin, comparable, unique};

const BUDGET: Duration = Duration::from_millis(200);

/// Global weights of version `v`: the hand-set ones with a few scaled by the version, so that
/// every version costs the same plan differently.
fn versioned(v: u64) -> Weights {
    let hand = Weights::hand_set();
    let mut p = [0.0; 30];
    for k in SubCost::ALL {
        p[k.index()] = hand.get(0, k.index(), 0);
    }
    for k in [SubCost::DrivingPath, SubCost::Jerk, SubCost::Progress, SubCost::Acceleration, SubCost::Headway] {
        p[k.index()] *= 1.0 + v as f64 / 50.0;
    }
    let mut w = Weights::global(&p).unwrap();
    w.version = v;
    w
}

/// The JSON a binary prints (`--json`), in [`comparable`] form; the binary must succeed.
fn run(exe: &str, args: &[&str]) -> serde_json::Value {
    let o = Command::new(bin(exe)).args(args).output().unwrap();
    assert!(o.status.success(), "{exe}: {}", String::from_utf8_lossy(&o.stderr));
    comparable(serde_json::from_slice(&o.stdout).unwrap())
}

/// `Σ_k w_k c_k` of a plan's sub-costs under global weights: its total, if `w` is what it used.
fn total_under(w: &Weights, plan: &ipc_types::Plan) -> f64 {
    plan.sub_costs.iter().enumerate().map(|(k, c)| w.get(0, k, 0) * c).sum()
}

#[test]
fn plans_over_the_service_equal_plans_in_process() {
    let name = unique("roundtrip");
    let dir = Scratch::new(&name);
    let _svc = Service::start(&name, &[], &dir.0.join("stderr"));
    let c = PlannerClient::connect(&name).unwrap();
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let mut eps = synthetic::suite(0);
    eps.extend(commonroad::load(&scenarios::ngsim_files()[3]).unwrap().into_iter().step_by(11).take(3));
    for ep in &eps {
        // A budget that cuts nothing: the service's plan is the planner's, bit for bit.
        let a = c.plan_snapshot(&ep.snapshot, Duration::from_secs(3)).unwrap();
        let local = planner.plan_joint(&ep.snapshot, &Weights::hand_set(), &RefineConfig::default()).unwrap();
        let local = local.to_wire(ep.snapshot.sequence);
        assert_eq!(a.plan().cut, 0, "{}", ep.name);
        assert_eq!(comparable(a.plan().to_json()), comparable(local.to_json()), "{}", ep.name);
        // The answer says what the scheduler did to the planning thread: some time on a CPU,
        // and on a CPU and waiting for one no longer than the service held the request.
        if std::path::Path::new("/proc/thread-self/schedstat").exists() {
            let r = a.response();
            let (cpu, waited, held) = (r.planner_cpu_ns, r.planner_waited_ns, r.sent_ns - r.received_ns);
            assert!(cpu > 0, "{}: no CPU time reported", ep.name);
            assert!(cpu + waited <= held + 200_000, "{}: {cpu} + {waited} ns over {held} ns", ep.name);
        }
    }
    // planner-client prints the same JSON as planner.
    let over = run(
        "planner-client",
        &["plan", "--service", &name, "--scenario", "overtake_slow", "--json", "--budget-ms", "3000"],
    );
    let local = run("planner", &["plan", "--scenario", "overtake_slow", "--json"]);
    assert_eq!(over, local);
}

/// CPU time of the calling thread.
fn thread_cpu() -> Duration {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::ThreadCPUTime);
    Duration::new(t.tv_sec as u64, t.tv_nsec as u32)
}

#[test]
fn a_client_polling_before_the_deadline_gets_the_same_plans_and_polls_only_there() {
    let name = unique("tail");
    let dir = Scratch::new(&name);
    let _svc = Service::start(&name, &[], &dir.0.join("stderr"));
    let connect = |wait| {
        let opts = client::Options { wait, ..client::Options::default() };
        PlannerClient::connect_with(&name, &opts).unwrap()
    };
    let events = connect(client::Wait::Events);
    // Polling from 2 ms before a 3 s deadline: the answers come long before it.
    let late_tail = connect(client::Wait::EventsThenSpin { tail: Duration::from_millis(2) });
    // A tail longer than the budget: polling from the moment of sending (the longest there is:
    // no overflow on the way).
    let whole = connect(client::Wait::EventsThenSpin { tail: Duration::MAX });
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let mut cpu = [Duration::ZERO; 3];
    let mut wall = [Duration::ZERO; 3];
    for ep in &synthetic::suite(0) {
        let local = planner.plan_joint(&ep.snapshot, &Weights::hand_set(), &RefineConfig::default()).unwrap();
        let local = comparable(local.to_wire(ep.snapshot.sequence).to_json());
        for (i, c) in [&events, &late_tail, &whole].into_iter().enumerate() {
            for _ in 0..5 {
                let (c0, t0) = (thread_cpu(), std::time::Instant::now());
                let a = c.plan_snapshot(&ep.snapshot, Duration::from_secs(3)).unwrap();
                cpu[i] += thread_cpu() - c0;
                wall[i] += t0.elapsed();
                assert_eq!(comparable(a.plan().to_json()), local, "{} (client {i})", ep.name);
            }
        }
    }
    // The longest budget there is, too (the service caps it; the client's sums must not overflow).
    let ep = &synthetic::suite(0)[0];
    assert_eq!(whole.plan_snapshot(&ep.snapshot, Duration::MAX).unwrap().plan().cut, 0);
    // Sleeping clients use little of their wait; the one polling throughout uses many times
    // more (a ratio: other tests' processes share the cores and may take the poller's). A
    // window placed wrong (polling from the start, or never) moves a share across.
    let share = |i: usize| cpu[i].as_secs_f64() / wall[i].as_secs_f64();
    let sleeping = share(0).max(share(1));
    assert!(sleeping < 0.5, "sleeping clients' CPU shares {:.2} {:.2}", share(0), share(1));
    assert!(share(2) > 3.0 * sleeping, "the polling client's CPU share {:.2} against {sleeping:.2}", share(2));
}

/// A service started with the learner's planner settings (`learner/planner.toml`) and learned
/// weights plans an NGSIM drive as `planner plan` does with the same file and weights, and
/// not as the default configuration does (so the file reached the planner).
#[test]
fn a_service_with_the_learners_config_plans_as_planner_does_with_it() {
    let name = unique("learned-config");
    let dir = Scratch::new(&name);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let config = root.join("learner/planner.toml");
    let weights = root.join("learner/weights/ngsim-w-bm.json");
    let (config, weights) = (config.to_str().unwrap(), weights.to_str().unwrap());
    let _svc = Service::start(&name, &["--config", config, "--weights", weights], &dir.0.join("stderr"));
    let file = scenarios::ngsim_files()[0].clone();
    let file = file.to_str().unwrap();
    let over = run(
        "planner-client",
        &["plan", "--service", &name, "--scenario", file, "--episode", "2", "--json", "--budget-ms", "5000"],
    );
    let args = ["plan", "--scenario", file, "--episode", "2", "--json", "--weights", weights];
    let local = run("planner", &[&args[..], &["--config", config]].concat());
    let default = run("planner", &args);
    assert_eq!(over, local);
    assert_ne!(over, default);
}

/// 100 weight versions pushed while two clients stream 2 000 requests: each plan's total is its
/// sub-costs weighted by exactly the version it reports (and not by its neighbours), and no
/// client ever sees the versions go backwards.
#[test]
fn weights_swapped_a_hundred_times_under_load_never_mix() {
    let name = unique("swaps");
    let dir = Scratch::new(&name);
    let state = dir.0.join("state");
    let _svc = Service::start(&name, &["--state-dir", state.to_str().unwrap()], &dir.0.join("stderr"));
    let versions: Vec<Weights> = (0..=100).map(versioned).collect();
    let versions = Arc::new(versions);
    let done = Arc::new(AtomicBool::new(false));
    let streams: Vec<_> = (0..2u64)
        .map(|who| {
            let (name, versions, done) = (name.clone(), versions.clone(), done.clone());
            thread::spawn(move || {
                let c = PlannerClient::connect(&name).unwrap();
                let ep = synthetic::family(if who == 0 { "lead_vehicle" } else { "cyclist_nudge" }, who).unwrap();
                let (mut last, mut seen) = (0u64, BTreeSet::new());
                for i in 0..1000u64 {
                    let mut r = c.request().unwrap();
                    r.set_snapshot(&ep.snapshot);
                    r.ids(i, who);
                    let a = r.plan(BUDGET).unwrap();
                    let p = a.plan();
                    let v = p.weights_version;
                    assert!(v >= last, "client {who}: version {v} after {last}");
                    last = v;
                    seen.insert(v);
                    let want = total_under(&versions[v as usize], p);
                    assert!(
                        (want - p.total_cost).abs() <= 1e-9 * want.abs().max(1.0),
                        "v{v}: {want} vs {}",
                        p.total_cost
                    );
                    for other in [v.saturating_sub(1), (v + 1).min(100)].into_iter().filter(|o| *o != v) {
                        let alt = total_under(&versions[other as usize], p);
                        assert!((alt - p.total_cost).abs() > 1e-9 * alt.abs().max(1.0), "v{v} also fits v{other}");
                    }
                }
                done.store(true, Ordering::Relaxed);
                seen
            })
        })
        .collect();
    let w = WeightsClient::connect(&name).unwrap();
    let mut pushed = 0;
    for v in 1..=100 {
        if done.load(Ordering::Relaxed) {
            break;
        }
        assert_eq!(w.push(&versions[v as usize]).unwrap(), v);
        pushed += 1;
        thread::sleep(Duration::from_millis(20));
    }
    let seen: BTreeSet<u64> = streams.into_iter().flat_map(|t| t.join().unwrap()).collect();
    eprintln!("{pushed} versions pushed; plans used {} of them", seen.len());
    assert!(pushed >= 50, "only {pushed} pushes during the stream");
    assert!(seen.len() >= 20, "the swaps happened during the stream: {} versions seen", seen.len());
    // An older version is refused, the current one stays.
    assert!(matches!(w.push(&versions[1]), Err(ClientError::Rejected(_))));
    assert_eq!(w.current().unwrap().version, pushed);
}

/// The server killed with SIGKILL mid-stream: the client's waiting request ends in a typed
/// `ServiceGone`, not a hang; restarted, the service plans again for the same client, with the
/// weights it had persisted.
#[test]
fn a_killed_server_is_a_typed_error_and_a_restart_resumes_with_the_persisted_weights() {
    let name = unique("kill");
    let dir = Scratch::new(&name);
    let state = dir.0.join("state");
    let svc = Service::start(&name, &["--state-dir", state.to_str().unwrap()], &dir.0.join("stderr"));
    assert_eq!(WeightsClient::connect(&name).unwrap().push(&versioned(7)).unwrap(), 7);
    // The client streams on this thread (its ports cannot move); another kills the service
    // once ten plans are through.
    let planned = Arc::new(AtomicU64::new(0));
    let killer = {
        let planned = planned.clone();
        thread::spawn(move || {
            let mut svc = svc;
            while planned.load(Ordering::Relaxed) < 10 {
                thread::sleep(Duration::from_millis(2));
            }
            svc.kill9();
            svc
        })
    };
    let c = PlannerClient::connect(&name).unwrap();
    let ep = synthetic::family("cut_in", 0).unwrap();
    let err = loop {
        match c.plan_snapshot(&ep.snapshot, BUDGET) {
            Ok(a) => {
                assert_eq!(a.plan().weights_version, 7);
                assert!(planned.fetch_add(1, Ordering::Relaxed) < 100_000, "the stream never saw the kill");
            }
            Err(e) => break e,
        }
    };
    assert!(matches!(err, ClientError::ServiceGone(_)), "{err}");
    let mut svc = killer.join().unwrap();
    svc.restart();
    let a = c.plan_snapshot(&ep.snapshot, BUDGET).unwrap();
    assert_eq!(a.plan().weights_version, 7, "resumed with the persisted weights");
    assert_eq!(a.plan().status().unwrap(), PlanStatus::Ok);
}

/// Random bytes written over the snapshot in loaned shared memory (sent without the client's own
/// checks): an answer every time — a plan, or a refusal with its reason — and the service goes
/// on serving.
#[test]
fn random_bytes_in_the_request_get_answers_and_the_service_keeps_serving() {
    let name = unique("bytes");
    let dir = Scratch::new(&name);
    let _svc = Service::start(&name, &[], &dir.0.join("stderr"));
    let c = PlannerClient::connect(&name).unwrap();
    let ep = synthetic::family("cut_in", 0).unwrap();
    let mut rng = scenarios::Rng::new(5);
    let (mut planned, mut refused) = (0, 0);
    for case in 0..300 {
        let mut r = c.request().unwrap();
        r.set_snapshot(&ep.snapshot);
        // The snapshot is `Pod`: any bytes are a value.
        let bytes = bytemuck::bytes_of_mut(r.snapshot_mut());
        // Mostly where the snapshot's data lies (its first 16 KiB), sometimes anywhere.
        let span = if case % 4 == 0 { bytes.len() } else { 16 * 1024 };
        for _ in 0..(1 + rng.next_u64() % 8) {
            let at = (rng.next_u64() as usize) % (span - 8);
            for b in &mut bytes[at..at + 1 + (rng.next_u64() % 8) as usize] {
                *b = rng.next_u64() as u8;
            }
        }
        match r.send_unchecked(BUDGET) {
            Ok(a) => {
                planned += 1;
                let p = a.plan();
                assert!(
                    p.total_cost.is_finite()
                        && p.trajectory.as_slice().iter().all(|s| s.x.is_finite() && s.v.is_finite())
                );
            }
            Err(ClientError::Rejected(why) | ClientError::Failed(why) | ClientError::Late(why)) => {
                refused += 1;
                assert!(!why.is_empty());
            }
            Err(e) => panic!("case {case}: {e}"),
        }
    }
    eprintln!("{planned} planned, {refused} refused");
    assert!(refused > 0 && planned > 0, "both outcomes exercised");
    assert!(c.plan_snapshot(&ep.snapshot, BUDGET).is_ok(), "still serving");
}

/// SIGTERM while a client streams: the service finishes the request in hand, flushes its log and
/// exits 0, and every request it answered with a plan is in the log.
#[test]
fn sigterm_mid_stream_loses_no_accepted_log_record() {
    let name = unique("term");
    let dir = Scratch::new(&name);
    let log = dir.0.join("log");
    let mut svc = Service::start(&name, &["--log-dir", log.to_str().unwrap()], &dir.0.join("stderr"));
    let planned = Arc::new(AtomicU64::new(0));
    let stream = {
        let (name, planned) = (name.clone(), planned.clone());
        thread::spawn(move || {
            let c = PlannerClient::connect(&name).unwrap();
            let ep = synthetic::family("lead_vehicle", 0).unwrap();
            let mut answered = Vec::new();
            for i in 0..100_000u64 {
                let mut r = c.request().unwrap();
                r.set_snapshot(&ep.snapshot);
                r.ids(i, 3);
                match r.plan(BUDGET) {
                    Ok(a) => {
                        answered.push(a.plan().sequence);
                        planned.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(_) => break,
                }
            }
            answered
        })
    };
    while planned.load(Ordering::Relaxed) < 50 {
        thread::sleep(Duration::from_millis(5));
    }
    let status = svc.terminate();
    assert!(status.success(), "exit status {status:?}: {}", svc.log_text());
    let answered = stream.join().unwrap();
    let text = svc.log_text();
    assert!(text.contains("dropped 0") || text.contains("0 dropped"), "{text}");
    let logged: BTreeSet<u64> = LogReader::new(&log, Position::default())
        .read_to_end()
        .unwrap()
        .iter()
        .filter(|r| r.header.outcome == ipc_types::PlanOutcome::Planned.code())
        .map(|r| r.snapshot.sequence)
        .collect();
    let missing: Vec<u64> = answered.iter().filter(|s| !logged.contains(s)).copied().collect();
    assert!(missing.is_empty(), "{} answered requests not in the log: {missing:?}", missing.len());
    assert!(answered.len() >= 50);
}

/// A log whose last record was torn by a crash (the service killed, the segment cut mid-record):
/// the reader yields every whole record and reports where the tail is; a restarted service
/// writes a new segment, which the same reader goes on into.
#[test]
fn a_torn_log_tail_is_recovered() {
    let name = unique("torn");
    let dir = Scratch::new(&name);
    let log = dir.0.join("log");
    let mut svc = Service::start(&name, &["--log-dir", log.to_str().unwrap()], &dir.0.join("stderr"));
    let c = PlannerClient::connect(&name).unwrap();
    let ep = synthetic::family("lead_vehicle", 0).unwrap();
    let plan_n = |c: &PlannerClient, from: u64, n: u64| {
        for i in from..from + n {
            let mut r = c.request().unwrap();
            r.set_snapshot(&ep.snapshot);
            r.ids(i, 9);
            r.plan(BUDGET).unwrap();
        }
    };
    plan_n(&c, 0, 10);
    // The writer flushes soon after each burst.
    thread::sleep(Duration::from_millis(300));
    svc.kill9();
    let (_, first) = segments(&log).unwrap().pop().unwrap();
    let bytes = std::fs::read(&first).unwrap();
    std::fs::write(&first, &bytes[..bytes.len() - 100]).unwrap();
    let mut reader = LogReader::new(&log, Position::default());
    let whole = reader.read_to_end().unwrap();
    assert_eq!(whole.len(), 9, "the nine whole records");
    assert_eq!(reader.tails.len(), 1);
    assert_eq!(reader.tails[0].path, first);
    svc.restart();
    plan_n(&c, 10, 5);
    thread::sleep(Duration::from_millis(300));
    let more = reader.read_to_end().unwrap();
    let seqs: Vec<u64> = more.iter().map(|r| r.snapshot.sequence).collect();
    assert_eq!(seqs, (10..15).collect::<Vec<_>>(), "the new segment's records, after the torn one");
    assert_eq!(segments(&log).unwrap().len(), 2);
}

/// A persisted weights file corrupted while the service was down: reported at start, and the
/// last good version is used.
#[test]
fn a_corrupt_persisted_weights_file_is_survived() {
    let name = unique("corrupt");
    let dir = Scratch::new(&name);
    let state = dir.0.join("state");
    let stderr = dir.0.join("stderr");
    let mut svc = Service::start(&name, &["--state-dir", state.to_str().unwrap()], &stderr);
    let w = WeightsClient::connect(&name).unwrap();
    assert_eq!(w.push(&versioned(3)).unwrap(), 3);
    assert_eq!(w.push(&versioned(4)).unwrap(), 4);
    assert!(svc.terminate().success());
    let newest = state.join("weights-4.json");
    let mut bytes = std::fs::read(&newest).unwrap();
    let at = bytes.len() - 40;
    bytes[at] ^= 0x04;
    std::fs::write(&newest, bytes).unwrap();
    svc.restart();
    assert_eq!(w.current().unwrap_or_else(|e| panic!("after the restart: {e:?}")).version, 3);
    let c = PlannerClient::connect(&name).unwrap();
    let a = c.plan_snapshot(&synthetic::family("lead_vehicle", 0).unwrap().snapshot, BUDGET).unwrap();
    assert_eq!(a.plan().weights_version, 3);
    let text = svc.log_text();
    assert!(text.contains("weights-4.json not used") && text.contains("checksum"), "{text}");
}

/// `planner-client`'s exit codes: 0 ok, 1 bad input, 2 no service, 3 no plan in time.
#[test]
fn planner_client_exit_codes() {
    let name = unique("exits");
    let dir = Scratch::new(&name);
    let code = |args: &[&str]| Command::new(bin("planner-client")).args(args).output().unwrap().status.code();
    assert_eq!(code(&["plan", "--service", &unique("nobody"), "--scenario", "cut_in"]), Some(2));
    let _svc = Service::start(&name, &[], &dir.0.join("stderr"));
    // A budget no load on the test machine can miss: this checks the exit code of success.
    assert_eq!(code(&["plan", "--service", &name, "--scenario", "cut_in", "--budget-ms", "5000"]), Some(0));
    assert_eq!(code(&["plan", "--service", &name, "--scenario", "no_such_family"]), Some(1));
    // 10 µs: no plan can be made in time.
    assert_eq!(code(&["plan", "--service", &name, "--scenario", "cut_in", "--budget-ms", "0.01"]), Some(3));
    let wfile = dir.0.join("w.json");
    std::fs::write(&wfile, versioned(12).to_json()).unwrap();
    assert_eq!(code(&["push", "--service", &name, "--weights", wfile.to_str().unwrap()]), Some(0));
    let o = Command::new(bin("planner-client")).args(["weights", "--service", &name]).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("version 12"), "{o:?}");
    assert_eq!(code(&["push", "--service", &name, "--weights", wfile.to_str().unwrap()]), Some(1), "not newer");
}

/// A client of `name` finds no server to plan with: the service is gone and took its ports.
fn assert_no_server(name: &str) {
    let snapshot = &synthetic::family("lead_vehicle", 0).unwrap().snapshot;
    let after = PlannerClient::connect(name).and_then(|c| c.plan_snapshot(snapshot, BUDGET).map(|_| ()));
    assert!(matches!(after, Err(ClientError::ServiceGone(_) | ClientError::Connect(_))), "{after:?}");
}

/// `--exit-with-parent`: when the process that started the service is killed (SIGKILL: it
/// cleans nothing up), the service stops as on SIGTERM, flushing its log and removing its ports.
#[test]
fn a_service_stops_when_the_process_that_started_it_is_killed() {
    use std::io::{BufRead, BufReader};
    let name = unique("orphan");
    let dir = Scratch::new(&name);
    let log = dir.0.join("log");
    let stderr = std::fs::File::create(dir.0.join("stderr")).unwrap();
    // A parent of its own that this test can kill: a shell that starts the service and waits.
    let mut parent = Command::new("sh")
        .arg("-c")
        .arg("\"$0\" --name \"$1\" --log-dir \"$2\" --exit-with-parent=$$ & echo $!; wait")
        .arg(bin("planner-service"))
        .arg(&name)
        .arg(&log)
        .stdout(std::process::Stdio::piped())
        .stderr(stderr)
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(parent.stdout.take().unwrap()).lines();
    let pid: u32 = lines.next().unwrap().unwrap().trim().parse().unwrap();
    assert!(lines.any(|l| l.is_ok_and(|l| l.starts_with("planner-service ready"))));
    let c = PlannerClient::connect(&name).unwrap();
    let ep = synthetic::family("lead_vehicle", 0).unwrap();
    c.plan_snapshot(&ep.snapshot, BUDGET).unwrap().plan();
    drop(c);
    parent.kill().unwrap();
    parent.wait().unwrap();
    // Gone (or a zombie waiting for whoever adopted it) within 20 s.
    let gone = || match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(stat) => stat.rsplit(')').next().is_some_and(|rest| rest.trim_start().starts_with('Z')),
    };
    let until = std::time::Instant::now() + Duration::from_secs(20);
    while !gone() && std::time::Instant::now() < until {
        thread::sleep(Duration::from_millis(20));
    }
    let text = std::fs::read_to_string(dir.0.join("stderr")).unwrap_or_default();
    if !gone() {
        let _ = Command::new("kill").arg("-9").arg(pid.to_string()).status();
        panic!("the service outlived its parent by 20 s: {text}");
    }
    // It stopped the clean way: the request it served is in its closed log, its ports are gone.
    assert!(text.contains("log closed: 1 records written, 0 dropped"), "{text}");
    // A client that connects now finds no server port (a killed service's would stay until
    // dead-node clean-up).
    assert_no_server(&name);
}

/// `--exit-with-parent=PID`: a service whose starter died before the service could watch it
/// (its parent is no longer PID) does not start: it says why and exits 0, no port opened.
#[test]
fn a_service_whose_starter_is_gone_before_it_can_watch_it_does_not_start() {
    let name = unique("orphaned");
    // A pid that started processes and is gone: a child that has exited and been reaped.
    let mut starter = Command::new("true").spawn().unwrap();
    let gone = starter.id();
    starter.wait().unwrap();
    let mut service = Command::new(bin("planner-service"))
        .args(["--name", &name])
        .arg(format!("--exit-with-parent={gone}"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let until = std::time::Instant::now() + Duration::from_secs(20);
    while service.try_wait().unwrap().is_none() && std::time::Instant::now() < until {
        thread::sleep(Duration::from_millis(20));
    }
    if service.try_wait().unwrap().is_none() {
        let _ = service.kill();
        panic!("a service whose starter ({gone}) was gone kept running for 20 s");
    }
    let o = service.wait_with_output().unwrap();
    let (out, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(err.contains(&format!("started this one ({gone}) is gone already")), "{err}");
    assert!(!out.contains("ready"), "{out}");
    assert_no_server(&name);
}

/// `--rt-priority N` puts the serving thread (and only that one) under `SCHED_FIFO` at N
/// between plans, the other planning thread being raised only while it plans (the service's
/// unit tests check the raising), or, where this machine does not allow real-time priorities,
/// refuses to start and says why.
#[test]
fn rt_priority_keeps_the_serving_thread_and_only_that_one_under_sched_fifo_between_plans() {
    let name = unique("rt");
    let dir = Scratch::new(&name);
    // Asked of the kernel independently of the service: may this user run a SCHED_FIFO task?
    let allowed = Command::new("chrt").args(["-f", "3", "true"]).status().is_ok_and(|s| s.success());
    let refused = |mut cmd: Command| {
        let o = cmd.args(["--name", &name, "--rt-priority", "3"]).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains("SCHED_FIFO priority 3") && err.contains("CAP_SYS_NICE"), "{err}");
    };
    if !allowed {
        refused(Command::new(bin("planner-service")));
        return;
    }
    // Allowed here (root, say): the refusal is seen as an unprivileged user, where there is one.
    let as_nobody = ["--reuid=65534", "--regid=65534", "--clear-groups"];
    let nobody = |args: &[&std::ffi::OsStr]| Command::new("setpriv").args(as_nobody).args(args).output();
    let refused_to_nobody = nobody(&["chrt".as_ref(), "-f".as_ref(), "3".as_ref(), "true".as_ref()])
        .is_ok_and(|o| o.status.code() == Some(1));
    // (Where nobody cannot run this checkout's binaries, there is nothing to run as nobody.)
    let runs_as_nobody =
        nobody(&[bin("planner-service").as_os_str(), "--help".as_ref()]).is_ok_and(|o| o.status.success());
    if refused_to_nobody && runs_as_nobody {
        let mut cmd = Command::new("setpriv");
        cmd.args(as_nobody).arg(bin("planner-service"));
        refused(cmd);
    }
    let log = dir.0.join("log");
    let svc = Service::start(&name, &["--rt-priority", "3", "--log-dir", log.to_str().unwrap()], &dir.0.join("stderr"));
    let c = PlannerClient::connect(&name).unwrap();
    let snapshot = synthetic::family("cut_in", 0).unwrap().snapshot;
    c.plan_snapshot(&snapshot, BUDGET).unwrap().plan();
    // (name, rt_priority, policy) of every thread: fields 40 and 41 of its stat line.
    let pid = svc.child.id();
    let threads_now = || {
        let mut threads = Vec::new();
        for task in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap() {
            let task = task.unwrap().path();
            let comm = std::fs::read_to_string(task.join("comm")).unwrap().trim().to_string();
            let stat = std::fs::read_to_string(task.join("stat")).unwrap();
            let fields: Vec<&str> = stat.rsplit(')').next().unwrap().split_whitespace().collect();
            threads.push((comm, fields[37].parse::<u32>().unwrap(), fields[38].parse::<u32>().unwrap()));
        }
        threads
    };
    let threads = threads_now();
    // While plans are made, both planning threads are seen at SCHED_FIFO 3 at least once.
    let planning = AtomicBool::new(true);
    let both_seen = std::thread::scope(|s| {
        let watcher = s.spawn(|| {
            let mut seen = false;
            while planning.load(Ordering::Relaxed) && !seen {
                let t = threads_now();
                seen = t.iter().filter(|t| t.0.starts_with("plan-") && (t.1, t.2) == (3, 1)).count() == 2;
            }
            seen
        });
        for _ in 0..200 {
            if watcher.is_finished() {
                break;
            }
            c.plan_snapshot(&snapshot, BUDGET).unwrap().plan();
        }
        planning.store(false, Ordering::Relaxed);
        watcher.join().unwrap()
    });
    assert!(both_seen, "the helper was never seen raised in 200 plans");
    let planning: Vec<_> = threads.iter().filter(|t| t.0.starts_with("plan-")).collect();
    assert_eq!(planning.len(), 2, "{threads:?}");
    let realtime: Vec<_> = planning.iter().filter(|t| (t.1, t.2) == (3, 1)).collect();
    assert_eq!(realtime.len(), 1, "not one planning thread at SCHED_FIFO 3 after a plan: {threads:?}");
    assert!(planning.iter().all(|t| (t.1, t.2) == (3, 1) || (t.1, t.2) == (0, 0)), "{threads:?}");
    let others: Vec<_> = threads.iter().filter(|t| !t.0.starts_with("plan-")).collect();
    assert!(others.len() >= 3, "{threads:?}");
    assert!(others.iter().all(|t| (t.1, t.2) == (0, 0)), "another thread real-time: {threads:?}");
}

/// `--lock-memory` locks every page the service maps: its locked size covers what it has
/// resident (its code among it), and it plans as usual. Where the kernel does not allow it (a
/// user without CAP_IPC_LOCK under a small RLIMIT_MEMLOCK), it refuses to start and says why.
#[test]
fn lock_memory_keeps_every_page_of_the_service_in_memory() {
    let name = unique("lock");
    let dir = Scratch::new(&name);
    let root = Command::new("id").arg("-u").output().is_ok_and(|o| o.stdout.trim_ascii() == b"0");
    // A 64 KiB limit; root keeps CAP_IPC_LOCK through it, so the refusal is seen as nobody.
    let mut cmd = Command::new("prlimit");
    cmd.arg("--memlock=65536:65536");
    if root {
        cmd.args(["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"]);
    }
    let o = cmd.arg(bin("planner-service")).args(["--name", &name, "--lock-memory"]).output();
    // (Where prlimit or setpriv is missing, or nobody cannot run this checkout's binaries,
    // there is no refusal to see.)
    if let Ok(o) = o {
        let err = String::from_utf8_lossy(&o.stderr);
        if !(o.status.code() == Some(127) || err.contains("failed to execute")) {
            assert_eq!(o.status.code(), Some(1), "{err}");
            assert!(err.contains("mlockall") && err.contains("CAP_IPC_LOCK"), "{err}");
        }
    }
    let limit = Command::new("sh").args(["-c", "ulimit -l"]).output().map(|o| o.stdout).unwrap_or_default();
    if !root && limit.trim_ascii() != b"unlimited" {
        return;
    }
    let status = |svc: &Service, key: &str| -> u64 {
        let text = std::fs::read_to_string(format!("/proc/{}/status", svc.child.id())).unwrap();
        let line = text.lines().find(|l| l.starts_with(key)).unwrap_or_else(|| panic!("no {key} in {text}"));
        line.split_whitespace().nth(1).unwrap().parse().unwrap()
    };
    let snapshot = synthetic::family("cut_in", 0).unwrap().snapshot;
    for lock in [false, true] {
        let args: &[&str] = if lock { &["--lock-memory"] } else { &[] };
        let svc = Service::start(&name, args, &dir.0.join(format!("stderr-{lock}")));
        let c = PlannerClient::connect(&name).unwrap();
        let answer = c.plan_snapshot(&snapshot, BUDGET).unwrap();
        assert!(answer.plan().candidates_costed > 0 && answer.plan().total_cost.is_finite());
        let (locked, resident) = (status(&svc, "VmLck:"), status(&svc, "VmRSS:"));
        if lock {
            assert!(locked >= resident * 9 / 10, "{locked} kB locked of {resident} kB resident");
            assert!(svc.log_text().contains("memory locked"), "{}", svc.log_text());
        } else {
            assert_eq!(locked, 0, "locked without being asked");
        }
    }
}

/// A service that cannot start says why exactly once, on stderr, and exits 1: through its log
/// by default, and plainly where `RUST_LOG` turns the log off.
#[test]
fn a_start_failure_is_said_once_whether_or_not_the_log_shows_errors() {
    let name = unique("start-failure");
    let dir = Scratch::new(&name);
    let missing = dir.0.join("no-such-weights.json");
    for filter in ["info", "off"] {
        let o = Command::new(bin("planner-service"))
            .env("RUST_LOG", filter)
            .args(["--name", &name, "--state-dir"])
            .arg(dir.0.join("state"))
            .arg("--weights")
            .arg(&missing)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "RUST_LOG={filter}: {err}");
        let said = err.lines().filter(|l| l.contains("no-such-weights.json")).count();
        assert_eq!(said, 1, "RUST_LOG={filter}: the reason {said} times in\n{err}");
    }
    assert_no_server(&name);
}
