//! `emgpipe`: the command line. It only composes the stage crates under `pipeline/`.

mod cli;
mod cohort;
mod merge;
mod run_config;

fn main() -> std::process::ExitCode {
    cli::main()
}
