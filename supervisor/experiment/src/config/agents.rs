//! Which program each robot of `swarm run` is: `[runtime] agent` (every
//! robot), `[[runtime.agents]]` (a mix: each entry a `program` and its
//! `share` of the swarm or its `count` of robots; the rest run
//! `runtime.agent`, or `swarm-agent`), or `swarm run --agent "CMD ARGS"`
//! (every robot, whatever the config says).
//!
//! Shares round by the largest remainder: an entry of share s is owed
//! s × robots robots; each entry gets the whole part, and the robots left
//! over go one each to the largest fractional parts (ties: the earlier entry;
//! the rest, `runtime.agent`, counts as the last entry). A slot's program is a
//! function of its index alone ([`Agents::assign`]): the programs are
//! interleaved in proportion along the slots, so robots that join later (a
//! scenario's `add`) keep the mix, and a restarted robot keeps its program.
//! `swarm sim` runs no program and ignores all of this.

use super::Checker;
use crate::error::InputError;
use serde::{Deserialize, Serialize};

/// `[[runtime.agents]]`: one program of a mixed swarm.
#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct AgentEntry {
    program: Vec<String>,
    share: Option<f64>,
    count: Option<i64>,
}

/// One program robots run, as the user named it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Program {
    /// The program and its arguments; `None`: `swarm-agent`, next to `swarm`.
    pub argv: Option<Vec<String>>,
    /// Where the config names it (line, column), `None` for `--agent` or
    /// the default.
    pub at: Option<(usize, usize)>,
}

impl Program {
    /// How a robot of this program is woken when the config says `key`:
    /// `swarm-agent` as the config says, any other program (a Python robot:
    /// its iceoryx2 binding opens only `ipc::Service`'s events) by socket.
    /// A slot's program is fixed ([`Agents::assign`]), so its wake-up is.
    pub fn wake(&self, key: super::runtime::Wake) -> super::runtime::Wake {
        match self.argv {
            None => key,
            Some(_) => super::runtime::Wake::Socket,
        }
    }

    /// How a person would write it: `swarm-agent`, or the words quoted
    /// where needed.
    pub fn display(&self) -> String {
        match &self.argv {
            None => "swarm-agent".into(),
            Some(argv) => {
                let quote = |w: &String| {
                    if !w.is_empty() && w.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=:@+,".contains(c)) {
                        w.clone()
                    } else {
                        format!("'{}'", w.replace('\'', "'\\''"))
                    }
                };
                argv.iter().map(quote).collect::<Vec<_>>().join(" ")
            }
        }
    }
}

/// The programs of a run and how many robots of each it starts with.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Agents {
    pub programs: Vec<Program>,
    /// Robots of each program among the first `robots` slots (they add up
    /// to `robots`).
    pub quotas: Vec<usize>,
}

impl Default for Agents {
    fn default() -> Agents {
        Agents { programs: vec![Program { argv: None, at: None }], quotas: vec![0] }
    }
}

impl Agents {
    /// Every robot runs `program`.
    pub fn every(program: Program, robots: usize) -> Agents {
        Agents { programs: vec![program], quotas: vec![robots] }
    }

    /// The program of each of the first `slots` slots. Slot k goes to the
    /// program furthest behind its share over slots 0..=k (quota × (k + 1)
    /// / robots minus what it has; ties: the earlier program), and, among
    /// the first `robots` slots, only to a program short of its quota: so
    /// the start has exactly the quotas, spread evenly, and slots beyond it
    /// go on in the same proportion.
    pub fn assign(&self, slots: usize) -> Vec<usize> {
        let robots: usize = self.quotas.iter().sum();
        let mut given = vec![0usize; self.quotas.len()];
        let mut out = Vec::with_capacity(slots);
        for k in 0..slots {
            let mut best: Option<(usize, i128)> = None;
            for (i, &q) in self.quotas.iter().enumerate() {
                if q == 0 || (k < robots && given[i] >= q) {
                    continue;
                }
                // q (k + 1) / robots − given, scaled by robots: exact.
                let behind = q as i128 * (k as i128 + 1) - given[i] as i128 * robots as i128;
                if best.is_none_or(|(_, b)| behind > b) {
                    best = Some((i, behind));
                }
            }
            let i = best.map_or(0, |b| b.0);
            given[i] += 1;
            out.push(i);
        }
        out
    }

    /// How each of the first `slots` slots' robot is woken when the config
    /// says `key` ([`Program::wake`] of the slot's program).
    pub fn wakes(&self, slots: usize, key: super::runtime::Wake) -> Vec<super::runtime::Wake> {
        self.assign(slots).into_iter().map(|p| self.programs[p].wake(key)).collect()
    }
}

/// `[runtime] agent` and `[[runtime.agents]]`, checked, for `robots`
/// robots; `cli`: `swarm run --agent`, which overrides both.
pub(super) fn check_agents(
    ck: &Checker,
    agent: Option<&Vec<String>>,
    entries: Option<&Vec<AgentEntry>>,
    robots: usize,
    cli: Option<&Vec<String>>,
) -> Result<Agents, InputError> {
    if let Some(argv) = cli {
        if argv.first().is_none_or(|p| p.is_empty()) {
            return Err(InputError::new(
                None,
                "--agent takes a program and its arguments, like \"python3 -m swarm_robot.formation\"",
            ));
        }
        return Ok(Agents::every(Program { argv: Some(argv.clone()), at: None }, robots));
    }
    let default = match agent {
        None => Program { argv: None, at: None },
        Some(argv) => Program { argv: Some(argv.clone()), at: checked_argv(ck, &["runtime", "agent"], argv)? },
    };
    let Some(entries) = entries else { return Ok(Agents::every(default, robots)) };
    let mut programs = Vec::new();
    let mut counts = Vec::new();
    let mut owed = Vec::new();
    for (i, e) in entries.iter().enumerate() {
        let idx = i.to_string();
        let key = |k: &'static str| ["runtime", "agents", idx.as_str(), k];
        let at = checked_argv(ck, &key("program"), &e.program)?;
        programs.push(Program { argv: Some(e.program.clone()), at });
        match (e.share, e.count) {
            (Some(s), None) if s.is_finite() && s > 0.0 && s <= 1.0 => owed.push((i, s * robots as f64)),
            (Some(s), None) => {
                return Err(ck.err(&key("share"), format!("`share` is a part of the swarm in (0, 1], got {s}")));
            }
            (None, Some(c)) if c >= 1 => counts.push((i, c as usize)),
            (None, Some(c)) => {
                return Err(ck.err(&key("count"), format!("`count` is a number of robots >= 1, got {c}")));
            }
            _ => {
                return Err(ck.err(
                    &["runtime", "agents", idx.as_str()],
                    "each `[[runtime.agents]]` entry gives its program either a `share` of the swarm (like 0.25) or a `count` of robots, one of them",
                ));
            }
        }
    }
    let counted: usize = counts.iter().map(|c| c.1).sum();
    let shared: f64 = owed.iter().map(|o| o.1).sum();
    let rest = robots as f64 - counted as f64 - shared;
    if rest < -1e-9 {
        return Err(ck.err(
            &["runtime", "agents"],
            format!(
                "the `[[runtime.agents]]` entries ask for {} robots ({counted} by count, {shared} by share), more than the swarm's {robots}",
                counted as f64 + shared
            ),
        ));
    }
    owed.push((programs.len(), rest.max(0.0)));
    programs.push(default);
    let mut quotas = vec![0usize; programs.len()];
    for (i, c) in counts {
        quotas[i] = c;
    }
    for (i, n) in
        largest_remainder(&owed.iter().map(|o| o.1).collect::<Vec<_>>(), robots - counted).into_iter().enumerate()
    {
        quotas[owed[i].0] = n;
    }
    Ok(Agents { programs, quotas })
}

/// Whole robots for each of `owed` (which add up to about `total`): the
/// whole parts, then one more each to the largest fractional parts, ties
/// to the earlier.
fn largest_remainder(owed: &[f64], total: usize) -> Vec<usize> {
    let mut out: Vec<usize> = owed.iter().map(|o| (o + 1e-9).floor() as usize).collect();
    let mut left = total.saturating_sub(out.iter().sum());
    let mut order: Vec<usize> = (0..owed.len()).collect();
    // Fractions within 1e-9 of each other tie (a third of 32 and the
    // rest, 32 − 2 × 32/3, differ in the last bit).
    let frac = |i: usize| ((owed[i] - out[i] as f64) * 1e9).round() as i64;
    order.sort_by(|&a, &b| frac(b).cmp(&frac(a)).then(a.cmp(&b)));
    for i in order {
        if left == 0 {
            break;
        }
        out[i] += 1;
        left -= 1;
    }
    out
}

/// A program's argv: a non-empty list whose first word is not empty.
/// Returns where it is written.
fn checked_argv(ck: &Checker, path: &[&str], argv: &[String]) -> Result<Option<(usize, usize)>, InputError> {
    let at = crate::error::locate(ck.src, path);
    if argv.first().is_none_or(|p| p.trim().is_empty()) {
        return Err(ck.err(
            path,
            format!(
                "`{}` is a program and its arguments, like [\"python3\", \"-m\", \"swarm_robot.formation\"]: its first word names the program",
                path.iter().filter(|s| s.parse::<usize>().is_err()).copied().collect::<Vec<_>>().join(".")
            ),
        ));
    }
    if argv.iter().any(|w| w.contains('\0')) {
        return Err(ck.err(path, "a program's words cannot hold a NUL character"));
    }
    Ok(at)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Experiment, Overrides, parse};
    use std::path::Path;

    fn parse_str(src: &str) -> Result<Experiment, InputError> {
        parse(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper/x.toml"), src, &Overrides::default())
    }

    const OK: &str = "[run]\nrobots = 32\nduration = 1.0\n[formation]\nshape = \"../shapes/triangle.txt\"\n[runtime]\n";

    fn argv(words: &[&str]) -> Option<Vec<String>> {
        Some(words.iter().map(|w| w.to_string()).collect())
    }

    #[test]
    fn the_default_is_swarm_agent_for_every_robot() {
        let e = parse_str(OK).unwrap();
        assert_eq!(e.agents, Agents::every(Program { argv: None, at: None }, 32));
        assert_eq!(e.agents.assign(40), vec![0; 40]);
        let e = parse_str(&format!("{OK}agent = [\"python3\", \"-m\", \"swarm_robot.formation\"]\n")).unwrap();
        assert_eq!(e.agents.programs[0].argv, argv(&["python3", "-m", "swarm_robot.formation"]));
        assert_eq!(e.agents.programs[0].at, Some((7, 9)));
        assert_eq!(e.agents.quotas, vec![32]);
    }

    #[test]
    fn counts_and_shares_round_by_the_largest_remainder() {
        let e = parse_str(&format!(
            "{OK}[[runtime.agents]]\nprogram = [\"a\"]\ncount = 4\n[[runtime.agents]]\nprogram = [\"b\"]\nshare = 0.1\n"
        ))
        .unwrap();
        // b is owed 3.2, the rest (swarm-agent) 24.8: 4 + 3 + 25.
        assert_eq!(e.agents.quotas, vec![4, 3, 25]);
        assert_eq!(e.agents.programs[2].argv, None);
        // Thirds of 32: 10.67 each; the two largest remainders tie, the earlier win.
        let e = parse_str(&format!(
            "{OK}[[runtime.agents]]\nprogram = [\"a\"]\nshare = 0.3333333333333333\n[[runtime.agents]]\nprogram = [\"b\"]\nshare = 0.3333333333333333\n"
        ))
        .unwrap();
        assert_eq!(e.agents.quotas, vec![11, 11, 10]);
        let e = parse_str(&format!("{OK}[[runtime.agents]]\nprogram = [\"a\"]\nshare = 1.0\n")).unwrap();
        assert_eq!(e.agents.quotas, vec![32, 0]);
    }

    /// The start has exactly the quotas, interleaved; slots past it keep the
    /// mix; a program of quota 0 never runs.
    #[test]
    fn slots_interleave_in_proportion() {
        let a = Agents { programs: vec![Program { argv: None, at: None }; 3], quotas: vec![28, 4, 0] };
        let slots = a.assign(64);
        assert_eq!(slots[..32].iter().filter(|&&p| p == 1).count(), 4);
        assert_eq!(slots[32..].iter().filter(|&&p| p == 1).count(), 4, "joins keep the mix: {slots:?}");
        assert!(!slots.contains(&2));
        let ones: Vec<usize> = (0..32).filter(|&k| slots[k] == 1).collect();
        assert_eq!(ones, vec![4, 12, 20, 28], "spread along the slots");
        for quotas in [vec![1, 1, 1], vec![5, 0, 2], vec![3, 7, 1], vec![1, 30, 1], vec![13, 6, 13]] {
            let n: usize = quotas.iter().sum();
            let a = Agents { programs: vec![Program { argv: None, at: None }; 3], quotas: quotas.clone() };
            let s = a.assign(n);
            for (i, &q) in quotas.iter().enumerate() {
                assert_eq!(s.iter().filter(|&&p| p == i).count(), q, "{quotas:?}: {s:?}");
            }
        }
    }

    #[test]
    fn bad_agents_are_located() {
        let cases = [
            ("agent = []\n", (7, 9), "its first word names the program"),
            ("agent = [\"\"]\n", (7, 9), "its first word names the program"),
            ("agent = \"python3 robot.py\"\n", (7, 9), "invalid type"),
            ("[[runtime.agents]]\nprogram = [\"a\"]\n", (7, 1), "either a `share`"),
            ("[[runtime.agents]]\nprogram = [\"a\"]\nshare = 0.5\ncount = 2\n", (7, 1), "one of them"),
            ("[[runtime.agents]]\nprogram = [\"a\"]\nshare = 1.5\n", (9, 9), "(0, 1]"),
            ("[[runtime.agents]]\nprogram = [\"a\"]\ncount = 0\n", (9, 9), ">= 1"),
            ("[[runtime.agents]]\nprogram = []\ncount = 1\n", (8, 11), "`runtime.agents.program`"),
            ("[[runtime.agents]]\nprogram = [\"a\"]\nshare = 0.5\nweight = 1\n", (10, 1), "unknown field"),
            (
                "[[runtime.agents]]\nprogram = [\"a\"]\ncount = 30\n[[runtime.agents]]\nprogram = [\"b\"]\nshare = 0.25\n",
                (7, 1),
                "more than the swarm's 32",
            ),
        ];
        for (text, (line, column), what) in cases {
            let e = parse_str(&format!("{OK}{text}")).unwrap_err();
            assert_eq!((e.line, e.column), (Some(line), Some(column)), "{text}: {e}");
            assert!(e.message.contains(what), "{text}: {e}");
        }
    }

    #[test]
    fn the_command_line_wins() {
        let over = Overrides { agent: Some(vec!["python3".into(), "r.py".into()]), ..Default::default() };
        let src = format!("{OK}[[runtime.agents]]\nprogram = [\"a\"]\ncount = 3\n");
        let e = parse(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper/x.toml"), &src, &over).unwrap();
        assert_eq!(e.agents, Agents::every(Program { argv: argv(&["python3", "r.py"]), at: None }, 32));
        assert_eq!(Program { argv: argv(&["python3", "my robot.py"]), at: None }.display(), "python3 'my robot.py'");
    }
}
