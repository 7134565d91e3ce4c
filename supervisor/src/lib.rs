//! The `swarm` binary's library: the CLI, the supervision of `swarm run`
//! (spawning, reaping, the standby pool, signals), `swarm sim --serve` and
//! `swarm bench`.
//!
//! The binary (`src/main.rs`) is a thin shell over this library. What an
//! experiment is and how it runs lives in `swarm-experiment`; what a run
//! leaves behind in `swarm-output`; the physics process in `swarm-physics`.
#![deny(unsafe_code)]

/// `println!` for what the CLI prints on stdout: a reader that has gone
/// (`swarm run … | head`) ends the process quietly instead of a panic.
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::stdout_line(format_args!($($arg)*), true)
    };
}

/// `print!` likewise.
macro_rules! out_raw {
    ($($arg:tt)*) => {
        $crate::stdout_line(format_args!($($arg)*), false)
    };
}

/// Writes to stdout (a newline after if `newline`); exits 0 at once when
/// stdout is a closed pipe, since nobody is left to read the rest.
#[doc(hidden)]
pub fn stdout_line(args: std::fmt::Arguments, newline: bool) {
    use std::io::Write;
    let mut o = std::io::stdout().lock();
    let r = o.write_fmt(args).and_then(|()| if newline { o.write_all(b"\n") } else { Ok(()) });
    match r {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        Err(e) => eprintln!("swarm: writing to stdout: {e}"),
        Ok(()) => {}
    }
}

pub mod bench;
pub mod cli;
pub mod serve;
pub mod supervise;
