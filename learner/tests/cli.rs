//! `planner-learner eval` on a directory of CommonRoad files that is not the vendored one: every
//! method writes one row per episode, and its aggregate is the mean of those rows.

use std::path::Path;
use std::process::Command;

fn eval(dir: &Path, args: &[&str], out: &Path) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_planner-learner"))
        .arg("eval")
        .arg("--episodes")
        .arg(dir)
        .args(args)
        .arg("--json")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
}

/// An empty directory of this test process's own (parallel tests each name theirs).
fn fresh_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `report` on `dir` with the weight files of `weights` and `args` besides: its terminal
/// output and its Markdown.
fn report(dir: &Path, weights: &Path, args: &[&str]) -> (String, String) {
    let md = dir.join("tables.md");
    let o = Command::new(env!("CARGO_BIN_EXE_planner-learner"))
        .args(["report", "--episodes"])
        .arg(dir)
        .arg("--weights-dir")
        .arg(weights)
        .args(args)
        .arg("--markdown")
        .arg(&md)
        .output()
        .unwrap();
    assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
    (String::from_utf8_lossy(&o.stdout).into_owned(), std::fs::read_to_string(&md).unwrap())
}

/// The cells of the first row of Markdown `md` that starts with `prefix`.
fn table_row(md: &str, prefix: &str) -> Vec<String> {
    let line = md.lines().find(|l| l.starts_with(prefix)).unwrap_or_else(|| panic!("no {prefix} in\n{md}"));
    line.split('|').map(|c| c.trim().to_string()).filter(|c| !c.is_empty()).collect()
}

/// One NGSIM scenario outside data/ngsim, with no manifest: every episode is a test episode.
fn one_file_dir(name: &str) -> std::path::PathBuf {
    let dir = fresh_dir(name);
    std::fs::copy(scenarios::ngsim_dir().join("USA_US101-6_1_T-1.xml.gz"), dir.join("copy.xml.gz")).unwrap();
    dir
}

#[test]
fn eval_writes_every_episode_of_every_method() {
    let dir = one_file_dir("learner-cli");
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/ngsim-w-bm.json");
    let methods: [&[&str]; 5] = [
        &["--baseline", "cv"],
        &["--baseline", "acc"],
        &["--baseline", "pt"],
        &["--weights", weights.to_str().unwrap()],
        &["--weights", weights.to_str().unwrap(), "--joint"],
    ];
    let mut names = None;
    for (i, args) in methods.iter().enumerate() {
        let doc = eval(&dir, args, &dir.join(format!("{i}.json")));
        let rows = doc["per_episode"].as_array().unwrap();
        assert!(rows.len() >= 10, "{args:?}: {} episodes", rows.len());
        // The same episodes, in the same order, whatever the method.
        let these: Vec<String> = rows.iter().map(|r| r["episode"].as_str().unwrap().to_string()).collect();
        assert!(these.iter().all(|n| n.starts_with("copy/")), "{these:?}");
        assert_eq!(names.get_or_insert_with(|| these.clone()), &these, "{args:?}");
        let l2: Vec<f64> = rows.iter().filter_map(|r| r["metrics"]["l2"][2].as_f64()).collect();
        assert_eq!(doc["episodes"].as_u64().unwrap() as usize, l2.len(), "{args:?}");
        let mean = l2.iter().sum::<f64>() / l2.len() as f64;
        let reported = doc["l2_3s"].as_f64().unwrap();
        assert!((mean - reported).abs() <= 1e-9 * mean.max(1.0), "{args:?}: rows' mean {mean}, aggregate {reported}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `eval --plans` writes the plans the metrics were taken of, with what another checker needs
/// to find the same moment in the file: for the human baseline each plan is the human's own
/// trajectory, every plan starts at the SDV's current pose, and a vehicle's episodes 1 s apart
/// are 10 of the file's steps apart. The nearest candidate's plans are not kept, and asking for
/// them is refused.
#[test]
fn eval_writes_the_plans_it_judged() {
    let dir = one_file_dir("learner-plans");
    for baseline in ["human", "cv"] {
        let plans = dir.join(format!("{baseline}.plans.json"));
        let doc = eval(&dir, &["--baseline", baseline, "--plans", plans.to_str().unwrap()], &dir.join("m.json"));
        let p: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&plans).unwrap()).unwrap();
        let eps = p["episodes"].as_array().unwrap();
        let rows = doc["per_episode"].as_array().unwrap();
        assert_eq!(eps.len(), doc["episodes"].as_u64().unwrap() as usize, "{baseline}");
        let mut steps = std::collections::HashMap::new();
        for (e, r) in eps.iter().zip(rows) {
            let name = e["episode"].as_str().unwrap();
            assert_eq!(name, r["episode"].as_str().unwrap());
            assert_eq!(e["overlap"], r["metrics"]["overlap"], "{name}");
            let (plan, human) = (e["plan"].as_array().unwrap(), e["human"].as_array().unwrap());
            assert_eq!(plan.len(), 31, "{name}: poses to 3 s");
            assert_eq!(plan[0], human[0], "{name}: both start at the SDV's pose");
            if baseline == "human" {
                assert_eq!(plan, human, "{name}");
            } else {
                assert_ne!(plan[30], human[30], "{name}: constant velocity is not the human");
            }
            let (vehicle, start) = name.rsplit_once('@').unwrap_or((name, "0"));
            let start: i64 = start.parse().unwrap();
            let t = e["time_step"].as_i64().unwrap();
            // Every episode of a vehicle has the same offset between its start and the file's step.
            let offset = *steps.entry(vehicle.to_string()).or_insert(t - start);
            assert_eq!(t - start, offset, "{name}");
        }
        assert!(steps.len() >= 10, "{baseline}: {} vehicles", steps.len());
    }
    let o = Command::new(env!("CARGO_BIN_EXE_planner-learner"))
        .args(["eval", "--episodes"])
        .arg(&dir)
        .args(["--baseline", "nearest", "--plans"])
        .arg(dir.join("n.json"))
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--plans"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A directory of NGSIM files with its own manifest, each file said to be of the overlap group
/// given (G1: train, G4: validation, G6: test).
fn dir_of(name: &str, files: &[(&str, &str)]) -> std::path::PathBuf {
    let dir = fresh_dir(name);
    let manifest = std::fs::read_to_string(scenarios::ngsim_dir().join("MANIFEST.csv")).unwrap();
    let mut mine = vec![manifest.lines().next().unwrap().to_string()];
    for (file, group) in files {
        let row = manifest.lines().find(|l| l.starts_with(&format!("{file},"))).unwrap();
        let mut cols: Vec<&str> = row.split(',').collect();
        cols[5] = group;
        mine.push(cols.join(","));
        std::fs::copy(scenarios::ngsim_dir().join(format!("{file}.gz")), dir.join(format!("{file}.gz"))).unwrap();
    }
    std::fs::write(dir.join("MANIFEST.csv"), mine.join("\n") + "\n").unwrap();
    dir
}

/// A train-split file and a small one said to be of a validation group.
fn two_file_dir(name: &str) -> std::path::PathBuf {
    dir_of(name, &[("USA_US101-6_1_T-1.xml", "G1"), ("USA_US101-1_1_T-1.xml", "G4")])
}

/// `train --floor NAME=MIN`: the weights written (served and latest) keep every floor, which a
/// run without them, on the same data and steps, falls below; the file records the floors by
/// name.
#[test]
fn train_keeps_the_floors_it_is_given() {
    let dir = two_file_dir("learner-floor");
    let train = |out: &Path, floors: &[&str]| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_planner-learner"));
        cmd.arg("train").arg("--episodes").arg(&dir).args(["--epochs", "2", "--limit", "8", "--batch", "8"]);
        cmd.args(["--rate", "2"]).args(floors).arg("--out").arg(out);
        let o = cmd.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
        v
    };
    let weight = |w: &serde_json::Value, k: &str| w[k].as_f64().unwrap_or(f64::NAN);
    let free = train(&dir.join("free.json"), &[]);
    let held =
        train(&dir.join("held.json"), &["--floor", "curvature=0.5", "--floor", "lateral_acceleration_violation=0.25"]);
    // Without floors both fall below them (else the floors would be seen to hold by accident).
    assert!(weight(&free["weights"], "curvature") < 0.5, "{}", free["weights"]);
    assert!(weight(&free["weights"], "lateral_acceleration_violation") < 0.25, "{}", free["weights"]);
    // The served weights, and the last epoch's where another epoch is served.
    let mut written = vec![&held["weights"]];
    written.extend(held["learned"].get("latest").map(|l| &l["weights"]));
    for w in written {
        assert!(weight(w, "curvature") >= 0.5, "{w}");
        assert!(weight(w, "lateral_acceleration_violation") >= 0.25, "{w}");
    }
    assert_eq!(
        held["learned"]["settings"]["floors"],
        serde_json::json!([
            { "sub_cost": "curvature", "min": 0.5 },
            { "sub_cost": "lateral_acceleration_violation", "min": 0.25 }
        ])
    );
    assert_eq!(free["learned"]["settings"]["floors"], serde_json::json!([]));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `train --init F` interrupted after an epoch that did not beat its start, then resumed: it
/// serves the same weights as a run that was never interrupted (the start, which every epoch
/// of this absurd step size makes worse), with the same history but for its timings.
#[test]
fn an_interrupted_init_run_resumes_to_what_an_uninterrupted_one_serves() {
    let dir = two_file_dir("learner-resume");
    let init = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/ngsim-w-bm.json");
    let train = |epochs: &str, out: &Path, resume: bool| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_planner-learner"));
        cmd.arg("train").arg("--episodes").arg(&dir).args(["--epochs", epochs, "--limit", "8", "--batch", "8"]);
        cmd.args(["--rate", "50", "--init"]).arg(&init).arg("--out").arg(out);
        if resume {
            cmd.arg("--resume");
        }
        let o = cmd.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    let read = |p: &Path| -> serde_json::Value { serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap() };
    let (resumed, straight) = (dir.join("resumed.json"), dir.join("straight.json"));
    train("1", &resumed, false);
    assert_eq!(read(&resumed)["learned"]["selected_epoch"], 0, "the start is not the best after epoch 1");
    let said = train("2", &resumed, true);
    assert!(said.contains("resuming after epoch 1"), "{said}");
    train("2", &straight, false);
    let (a, b) = (read(&resumed), read(&straight));
    assert_eq!(a["learned"]["selected_epoch"], b["learned"]["selected_epoch"]);
    assert_eq!(a["weights"], b["weights"], "served weights");
    assert_eq!(a["version"], b["version"]);
    let untimed = |v: &serde_json::Value| -> Vec<serde_json::Value> {
        let mut h = v["learned"]["history"].as_array().unwrap().clone();
        for e in &mut h {
            let e = e.as_object_mut().unwrap();
            e.remove("seconds");
            e.remove("examples_per_s");
        }
        h
    };
    assert_eq!(untimed(&a).len(), 2);
    assert_eq!(untimed(&a), untimed(&b));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `train` validates each epoch on the episodes `eval --split validation` judges (every one
/// with the 3 s of recorded future its metric needs, not only those with the 5 s learning
/// horizon), with the same figure; and `--resume` refuses a checkpoint whose epochs were
/// validated on another set, whose figures its new epochs could not be compared with.
#[test]
fn train_validates_on_what_eval_judges_and_resumes_only_on_the_same_set() {
    let dir = two_file_dir("learner-validation");
    let out = dir.join("w.json");
    let train = |extra: &[&str]| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_planner-learner"));
        cmd.arg("train").arg("--episodes").arg(&dir).args(["--limit", "8", "--batch", "8"]);
        cmd.args(extra).arg("--out").arg(&out).output().unwrap()
    };
    let o = train(&["--epochs", "1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let file: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let validated = &file["learned"]["history"][0]["validation"];
    // With no `--init` the one epoch is what the file serves: judged again by `eval`.
    assert_eq!(file["learned"]["selected_epoch"], 1);
    let judged = eval(
        &dir,
        &["--weights", out.to_str().unwrap(), "--behaviour-only", "--split", "validation"],
        &dir.join("v.json"),
    );
    // USA_US101-1 (6.1 s): far fewer start times with 5 s of future than with 3 s.
    assert!(judged["episodes"].as_u64().unwrap() >= 4, "{judged}");
    assert_eq!(validated["episodes"], judged["episodes"]);
    assert_eq!(validated["l2_3s"], judged["l2_3s"]);
    // Resumed against the vendored validation split (119 episodes): refused, file untouched.
    let before = std::fs::read_to_string(&out).unwrap();
    let o = train(&["--epochs", "2", "--resume", "--validate", scenarios::ngsim_dir().to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("another validation set"), "{err}");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), before);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `report` on a directory outside data/ngsim: its paired-differences table agrees with the
/// per-episode rows `eval --json` writes for the same two methods (the mean difference, the
/// episodes and drives counted, which is nearer how often, the share of the episodes where the
/// human changes lanes), and each interval holds its mean.
/// Oracle ACC is fitted on the vendored train split, there being none among these episodes.
#[test]
fn report_pairs_what_eval_writes_episode_by_episode() {
    let dir = one_file_dir("learner-report");
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights");
    let (stdout, md) = report(&dir, &weights, &[]);
    assert!(stdout.contains("none among the given episodes"), "{stdout}");
    let w = weights.join("ngsim-w-bm.json");
    let w = w.to_str().unwrap();
    // Each episode's name, L2 at 3 s, and whether the human changes lanes in it.
    let per = |args: &[&str], out: &str| -> Vec<(String, f64, bool)> {
        let doc = eval(&dir, args, &dir.join(out));
        let rows = doc["per_episode"].as_array().unwrap();
        rows.iter()
            .map(|r| {
                let human = r["human_behaviour"].as_str().unwrap();
                assert!(["keep_lane", "change_left", "change_right"].contains(&human), "{r}");
                (
                    r["episode"].as_str().unwrap().to_string(),
                    r["metrics"]["l2"][2].as_f64().unwrap(),
                    human != "keep_lane",
                )
            })
            .collect()
    };
    let (a, b) = (per(&["--weights", w], "b.json"), per(&["--weights", w, "--joint"], "j.json"));
    assert_eq!(a.iter().map(|r| &r.0).collect::<Vec<_>>(), b.iter().map(|r| &r.0).collect::<Vec<_>>());
    let diffs: Vec<f64> = a.iter().zip(&b).map(|(x, y)| y.1 - x.1).collect();
    let mut drives: Vec<&str> = a.iter().map(|r| r.0.split('@').next().unwrap()).collect();
    drives.sort();
    drives.dedup();
    let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
    let r = table_row(&md, "| B+M w | B+M+J w |");
    assert_eq!(r[2], diffs.len().to_string(), "{r:?}");
    assert_eq!(r[3], drives.len().to_string(), "{r:?}");
    assert!(drives.len() > 1 && drives.len() < diffs.len(), "{} drives, {} episodes", drives.len(), diffs.len());
    let shown: f64 = r[4].parse().unwrap();
    assert!((shown - mean).abs() <= 0.0005 + 1e-9, "{r:?}: the rows' mean difference is {mean:+.4}");
    let nearer = diffs.iter().filter(|d| **d < -0.01).count();
    let farther = diffs.iter().filter(|d| **d > 0.01).count();
    assert_eq!(r[6], format!("{nearer} / {farther}"), "{r:?}");
    // The lane-change episodes' share of the mean, and how many there are.
    let changes: Vec<f64> = a.iter().zip(&diffs).filter(|(x, _)| x.2).map(|(_, d)| *d).collect();
    assert!(!changes.is_empty() && changes.len() < diffs.len(), "{} lane changes", changes.len());
    let (part, n) = r[8].split_once(" (").unwrap();
    assert_eq!(n, format!("{} episodes)", changes.len()), "{r:?}");
    let part: f64 = part.parse().unwrap();
    let want = changes.iter().sum::<f64>() / diffs.len() as f64;
    assert!((part - want).abs() <= 0.0005 + 1e-9, "{r:?}: the lane changes' share is {want:+.4}");
    // Every pair's interval holds its mean, and "decided" says whether it leaves out 0.
    let pairs: Vec<&str> = md.lines().skip_while(|l| !l.starts_with("Paired differences")).collect();
    assert!(pairs.iter().filter(|l| l.starts_with("| B+M") || l.starts_with("| PT")).count() >= 9, "{md}");
    for l in pairs.iter().filter(|l| l.starts_with("| ") && !l.starts_with("| first")) {
        let c: Vec<&str> = l.split('|').map(str::trim).filter(|c| !c.is_empty()).collect();
        let m: f64 = c[4].parse().unwrap();
        let (lo, hi) = c[5].trim_matches(['[', ']']).split_once(',').unwrap();
        let (lo, hi): (f64, f64) = (lo.trim().parse().unwrap(), hi.trim().parse().unwrap());
        assert!(lo <= m + 5e-4 && m <= hi + 5e-4, "{l}");
        let leaves_out_zero = lo > 0.0 || hi < 0.0;
        if leaves_out_zero {
            assert_eq!(c[7], "yes", "{l}");
        }
        if lo < 0.0 && hi > 0.0 {
            assert_eq!(c[7], "no", "{l}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--split` with several splits pools them: `eval`'s episodes are both splits' (its mean L2
/// at 3 s the episode-weighted mean of the two splits' own evaluations), and `report`'s tables
/// and pairs count every episode and every drive of both, under a title that names both. An
/// unknown split is refused.
#[test]
fn eval_and_report_pool_the_splits_they_are_given() {
    let dir = dir_of("learner-pool", &[("USA_US101-1_1_T-1.xml", "G4"), ("USA_US101-6_1_T-1.xml", "G6")]);
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights");
    let w = weights.join("ngsim-w-bm.json");
    let w = w.to_str().unwrap();
    // Each episode's name and L2 at 3 s, and the aggregate's.
    let per = |splits: &[&str], out: &str| -> (Vec<(String, f64)>, f64) {
        let mut args = vec!["--weights", w, "--split"];
        args.extend_from_slice(splits);
        let doc = eval(&dir, &args, &dir.join(out));
        let rows = doc["per_episode"].as_array().unwrap();
        let rows = rows
            .iter()
            .map(|r| (r["episode"].as_str().unwrap().to_string(), r["metrics"]["l2"][2].as_f64().unwrap()))
            .collect();
        (rows, doc["l2_3s"].as_f64().unwrap())
    };
    let (v, _) = per(&["validation"], "v.json");
    let (t, _) = per(&["test"], "t.json");
    let (p, p_mean) = per(&["test", "validation"], "p.json");
    assert!(!v.is_empty() && !t.is_empty(), "{} validation and {} test episodes", v.len(), t.len());
    let mut both: Vec<&String> = v.iter().chain(&t).map(|r| &r.0).collect();
    let mut pooled: Vec<&String> = p.iter().map(|r| &r.0).collect();
    both.sort();
    pooled.sort();
    assert_eq!(pooled, both);
    let want = v.iter().chain(&t).map(|r| r.1).sum::<f64>() / (v.len() + t.len()) as f64;
    assert!((p_mean - want).abs() < 1e-9, "pooled mean {p_mean}, the two splits' {want}");
    let mut drives: Vec<&str> = pooled.iter().map(|e| e.split('@').next().unwrap()).collect();
    drives.sort();
    drives.dedup();

    let (_, md) = report(&dir, &weights, &["--split", "validation", "test"]);
    assert!(md.starts_with("Table I — validation and test splits:"), "{md}");
    let row = table_row(&md, "| B+M w |");
    assert_eq!(row[1], p.len().to_string(), "{row:?}");
    let shown: f64 = row[4].parse().unwrap();
    assert!((shown - want).abs() <= 0.005 + 1e-9, "{row:?}: the pooled mean is {want:.4}");
    let pair = table_row(&md, "| B+M w | B+M+J w |");
    assert_eq!(pair[2], p.len().to_string(), "{pair:?}");
    assert_eq!(pair[3], drives.len().to_string(), "{pair:?}");

    let o = Command::new(env!("CARGO_BIN_EXE_planner-learner"))
        .args(["eval", "--episodes"])
        .arg(&dir)
        .args(["--weights", w, "--split", "test", "tset"])
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("invalid value 'tset'"));
    let _ = std::fs::remove_dir_all(&dir);
}
