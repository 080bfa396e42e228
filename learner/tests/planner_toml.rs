//! `learner/planner.toml` is the planner configuration the learner learns and evaluates with,
//! in the form `planner-service --config` reads: a service given it plans as the tables did.

use std::path::PathBuf;

fn committed() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("planner.toml")
}

#[test]
fn the_committed_file_is_what_planner_learner_config_writes() {
    let text = std::fs::read_to_string(committed()).unwrap();
    assert_eq!(
        text,
        learner::planner_toml().unwrap(),
        "learner/planner.toml is stale: `target/release/planner-learner config --out learner/planner.toml`"
    );
}

#[test]
fn the_service_reads_it_as_the_learners_planner_configuration() {
    let cli = service::Cli { name: Some("t".into()), config: Some(committed()), ..service::Cli::default() };
    let read = service::Config::from_cli(cli).unwrap().planner;
    assert_eq!(read, learner::planner_config());
    // The file is not the service's default (else serving without it would be the same).
    assert_ne!(read, planner::PlannerConfig::default());
    assert!(planner::Planner::new(read).is_ok());
}
