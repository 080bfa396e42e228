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

#[test]
fn eval_writes_every_episode_of_every_method() {
    let dir = std::env::temp_dir().join(format!("learner-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // One scenario outside data/ngsim (no manifest there: every episode is a test episode).
    let src = scenarios::ngsim_dir().join("USA_US101-6_1_T-1.xml.gz");
    std::fs::copy(&src, dir.join("copy.xml.gz")).unwrap();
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
