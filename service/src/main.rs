use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    service::main_with(service::Cli::parse())
}
