//! The `neumann` binary: parses the command line and calls the library.
//! Exit status 0 on success, 1 when a check fails, 2 on bad input.

mod cli;

use clap::Parser;

fn main() {
    let parsed = cli::Cli::parse();
    let code = match cli::run(parsed) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("neumann: error: {e}");
            2
        }
    };
    std::process::exit(code);
}
