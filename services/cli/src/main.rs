//! `bilateral`: the operator's command. Parses arguments and hands over to the library.

use clap::Parser;

fn main() -> std::process::ExitCode {
    cli::console::init_logging();
    cli::main(cli::Cli::parse())
}
