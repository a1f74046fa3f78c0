//! The `synthgen` command line: parses the arguments ([`cli`]), runs the command and prints an
//! error with its chain of causes; the work itself is in the library crate.

use std::process::ExitCode;

use clap::Parser;

mod cli;

/// Label generation allocates and frees a few megabytes of per-camera buffers every frame; glibc's
/// malloc hands much of that back to the kernel and faults it in again (a tenth of a labels-only
/// render's time in page faults and `madvise`), mimalloc keeps it: 4 % less wall time, a third of
/// the system time, labels unchanged.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // A closed pipe (`synthgen … | head`) is not a failure.
            if err.chain().any(|c| c.downcast_ref::<std::io::Error>().is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)) {
                return ExitCode::SUCCESS;
            }
            eprintln!("error: {err}");
            for cause in err.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            err.downcast_ref::<cli::Exit>().map_or(ExitCode::FAILURE, |exit| ExitCode::from(exit.status))
        }
    }
}
