use std::process::ExitCode;

use clap::Parser;
use tracing_subscriber::EnvFilter;

fn main() -> ExitCode {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(ansi).init();
    match service::Config::from_cli(service::Cli::parse()) {
        Ok(cfg) => service::run(cfg),
        Err(e) => {
            eprintln!("planner-service: {e}");
            ExitCode::from(2)
        }
    }
}
