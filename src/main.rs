//! `navrl`: train, run, evaluate and benchmark navigation policies.
//!
//! The only place that knows every crate: each subcommand parses its flags and hands
//! over to one service or library.

mod cli;

fn main() -> std::process::ExitCode {
    cli::run()
}
