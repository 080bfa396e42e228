use std::process::ExitCode;

use clap::Parser;
use tracing_subscriber::EnvFilter;

fn main() -> ExitCode {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).init();
    match service::Config::from_cli(service::Cli::parse()) {
        Ok(cfg) => service::run(cfg),
        Err(e) => {
            eprintln!("planner-service: {e}");
            ExitCode::from(2)
        }
    }
}
