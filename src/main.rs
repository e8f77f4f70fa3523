//! The `neumann` binary: parses the command line and calls the library.
//! Exit status 0 on success, 1 when a check fails, 2 on bad input; a
//! signal (SIGINT, SIGTERM, SIGHUP) removes the temporaries and exits with
//! 128 + its number.

mod cli;

use clap::Parser;

fn main() {
    let parsed = cli::Cli::parse();
    if let Err(e) = neumann::output::remove_temporaries_on_signal() {
        eprintln!("neumann: warning: {e}; an interrupted run may leave temporaries");
    }
    let code = match cli::run(parsed) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("neumann: error: {e}");
            e.exit_code()
        }
    };
    std::process::exit(code);
}
