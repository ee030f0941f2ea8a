//! The `flexloop` command: parses arguments, calls the library, prints.

mod cli;

fn main() {
    quiet_on_a_closed_pipe();
    std::process::exit(cli::run());
}

/// A reader that stops reading (`flexloop regress | head`) ends the command as it ends `ls`,
/// by SIGPIPE, instead of a panic in the next `println!`: Rust ignores SIGPIPE at start-up,
/// so writes fail with `EPIPE` and `print!` panics on it.
fn quiet_on_a_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: restoring a signal's default disposition before any thread starts touches no
    // memory of this program; `signal` is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
