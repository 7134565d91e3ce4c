//! The robot programs of a run, found before any process starts: each the
//! way `execvp` finds it (a name with a `/` is a path, from the folder
//! `swarm` runs in; a bare name is looked up in each folder of `PATH`), and
//! refused with its name and where it was written when it is missing or
//! not executable. The programs come from the user's own config or command
//! line only: physics asks for a robot by slot, never for a program.

use std::path::{Path, PathBuf};
use swarm_experiment::config::agents::Program;
use swarm_experiment::config::{Experiment, Wake};
use swarm_experiment::error::InputError;
use swarm_transport::sys;

/// A program, found: what to execute, with which `argv[0]` and arguments.
#[derive(Clone, Debug)]
pub struct Resolved {
    pub exe: PathBuf,
    pub argv0: String,
    pub args: Vec<String>,
    /// As the user wrote it (for messages and the summary).
    pub shown: String,
    /// How its robots are woken (`Program::wake`): a semaphore is told by
    /// `--wake semaphore`, which only swarm-agent takes.
    pub wake: Wake,
}

/// Every program of `exp`, found; `swarm_agent` finds the default one.
pub fn resolve(
    exp: &Experiment,
    swarm_agent: impl Fn() -> Result<PathBuf, InputError>,
) -> Result<Vec<Resolved>, InputError> {
    let mut out = Vec::with_capacity(exp.agents.programs.len());
    for (p, &quota) in exp.agents.programs.iter().zip(&exp.agents.quotas) {
        let (shown, wake) = (p.display(), p.wake(exp.runtime.wake));
        let resolved = match &p.argv {
            // Never run (the mix gives it no slot): it need not exist.
            _ if quota == 0 => Resolved { exe: PathBuf::new(), argv0: String::new(), args: Vec::new(), shown, wake },
            None => {
                let exe = swarm_agent()?;
                Resolved { argv0: exe.display().to_string(), exe, args: Vec::new(), shown, wake }
            }
            Some(argv) => Resolved {
                exe: find(&argv[0], std::env::var_os("PATH").as_deref()).map_err(|why| located(exp, p, why))?,
                argv0: argv[0].clone(),
                args: argv[1..].to_vec(),
                shown,
                wake,
            },
        };
        out.push(resolved);
    }
    Ok(out)
}

/// Why a robot program cannot be run, as `execvp` would find it.
#[derive(Debug, thiserror::Error)]
pub enum FindError {
    #[error("{} was not found: no such file", .0.display())]
    Missing(PathBuf),
    #[error("{} cannot be used: {source}", path.display())]
    Unusable { path: PathBuf, source: std::io::Error },
    #[error("{} is not a program: not a file", .0.display())]
    NotAFile(PathBuf),
    #[error(
        "{} is not executable (make it so with `chmod +x`, or name its interpreter first, like [\"python3\", \"{}\"])",
        .0.display(),
        .0.display()
    )]
    NotExecutable(PathBuf),
    #[error("`{0}` was not found in any folder of PATH")]
    NotInPath(String),
}

/// The error for program `p`, at the place its config names it.
fn located(exp: &Experiment, p: &Program, why: FindError) -> InputError {
    let what = format!("the robot program `{}`: {why}", p.display());
    match p.at {
        Some((line, column)) => InputError::at(&exp.origin.config_path, line, column, what),
        None => InputError::new(None, format!("--agent: {what}")),
    }
}

/// Where `execvp` would find `name` in `path` (`$PATH`; unset: its default,
/// `/bin:/usr/bin`), or why it would not.
pub fn find(name: &str, path: Option<&std::ffi::OsStr>) -> Result<PathBuf, FindError> {
    if name.contains('/') {
        let p = PathBuf::from(name);
        check(&p)?;
        return Ok(std::path::absolute(&p).unwrap_or(p));
    }
    let dirs = path.map_or_else(|| "/bin:/usr/bin".into(), |p| p.to_string_lossy().into_owned());
    let mut refused = None;
    for dir in dirs.split(':') {
        // An empty entry is the current folder, as for execvp.
        let candidate = Path::new(if dir.is_empty() { "." } else { dir }).join(name);
        match check(&candidate) {
            Ok(()) => return Ok(candidate),
            Err(why) if candidate.exists() => refused = refused.or(Some(why)),
            Err(_) => {}
        }
    }
    Err(refused.unwrap_or_else(|| FindError::NotInPath(name.to_string())))
}

/// A program is a file this process may execute.
fn check(p: &Path) -> Result<(), FindError> {
    match std::fs::metadata(p) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(FindError::Missing(p.to_path_buf())),
        Err(source) => Err(FindError::Unusable { path: p.to_path_buf(), source }),
        Ok(m) if !m.is_file() => Err(FindError::NotAFile(p.to_path_buf())),
        Ok(_) if !sys::executable(p) => Err(FindError::NotExecutable(p.to_path_buf())),
        Ok(_) => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn programs_are_found_as_execvp_finds_them() {
        let dir = tempfile::tempdir().unwrap();
        let (bin, other) = (dir.path().join("bin"), dir.path().join("other"));
        std::fs::create_dir_all(&bin).unwrap();
        std::fs::create_dir_all(&other).unwrap();
        let robot = bin.join("robot");
        std::fs::write(&robot, "#!/bin/sh\n").unwrap();
        std::fs::set_permissions(&robot, std::fs::Permissions::from_mode(0o755)).unwrap();
        let plain = other.join("robot");
        std::fs::write(&plain, "not a program").unwrap();
        let path = format!("{}:{}", other.display(), bin.display());
        // A non-executable file earlier in PATH is passed over, as by execvp.
        assert_eq!(find("robot", Some(path.as_ref())).unwrap(), robot);
        let e = find("robot", Some(other.as_os_str())).unwrap_err().to_string();
        assert!(e.contains("is not executable") && e.contains("chmod +x"), "{e}");
        let e = find("no-such-robot", Some(path.as_ref())).unwrap_err().to_string();
        assert!(e.contains("not found") && e.contains("PATH"), "{e}");
        assert_eq!(find(robot.to_str().unwrap(), None).unwrap(), robot);
        let e = find(bin.to_str().unwrap(), None).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("not a file"), "{e}");
        let e = find("./surely/missing", None).unwrap_err().to_string();
        assert!(e.contains("./surely/missing was not found"), "{e}");
    }
}
