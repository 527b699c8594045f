//! Command-line adapters of isa-core's types (clap's traits cannot be implemented on a
//! foreign type): the `--task` parser both binaries (`firmware-sim`, `isa`) use, so that
//! [`TaskId`] stays the one list of the built-in tasks, and [`TaskArgs`], the pair `--task T |
//! --scenario FILE` both flatten into their commands; the `--policy` parser of
//! [`ScriptedPolicy`], and the cutting of echoed input in error messages ([`excerpt`],
//! [`cut_echoes`]) both print through.

use std::path::PathBuf;

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use isa_core::scripted::ScriptedPolicy;
use isa_core::skirmish::ScenarioError;
use isa_core::task::{TaskDef, TaskId};

/// Which task a command plays: a built-in one (`--task`) or a skirmish scenario file
/// (`--scenario`), at most one of the two (both is clap's error); neither is the command's
/// default.
#[derive(clap::Args, Debug, Clone, Default, PartialEq)]
pub struct TaskArgs {
    /// The task: a grid task or a built-in skirmish scenario; with a policy file or a run, it
    /// must be theirs [default when neither --task nor --scenario is given: navigation
    /// (`isa scope`, `train`, `bench`, firmware-sim), the run's or 3m (`isa render`), the
    /// checkpoint's (`isa train --resume`); `isa replay` and `scripted` need one].
    #[arg(long, value_parser = task_parser(), conflicts_with = "scenario")]
    pub task: Option<TaskId>,
    /// A skirmish scenario file (isa-core's text format, as `isa-core/scenarios/*.scn` and
    /// `isa-core/scenarios/examples/5m_vs_6m.scn`) instead of a built-in task; its errors
    /// name the line. A run records it (name, hash, text); a policy of it runs only on a file
    /// of the same name and bytes.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
}

/// Why [`TaskArgs::def`] could not give the task.
#[derive(Debug)]
pub enum TaskArgsError {
    /// The scenario file could not be read.
    Read(PathBuf, std::io::Error),
    /// The scenario file does not parse (its error names the line).
    Parse(PathBuf, ScenarioError),
}

impl std::fmt::Display for TaskArgsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TaskArgsError::Read(p, e) => write!(f, "reading {}: {e}", p.display()),
            TaskArgsError::Parse(p, e) => write!(f, "{}: {e}", p.display()),
        }
    }
}

impl std::error::Error for TaskArgsError {}

impl TaskArgs {
    /// The task named, or `default` when neither flag is given: a scenario file read,
    /// parsed and tagged with the hash of its bytes ([`TaskDef::from_scenario_text`]).
    pub fn def(&self, default: TaskId) -> Result<TaskDef, TaskArgsError> {
        match (&self.task, &self.scenario) {
            (Some(t), _) => Ok((*t).into()),
            (None, Some(path)) => {
                let text = std::fs::read_to_string(path)
                    .map_err(|e| TaskArgsError::Read(path.clone(), e))?;
                TaskDef::from_scenario_text(&text)
                    .map_err(|e| TaskArgsError::Parse(path.clone(), e))
            }
            (None, None) => Ok(default.into()),
        }
    }
}

/// `--task`: one of [`TaskId::ALL`]'s names (`navigation`, ..., `3m`, `2s_vs_1sc`), in its
/// order, each with its [`summary`](TaskId::summary) as the help; an unknown name is clap's
/// usual "invalid value" error listing the possible ones.
pub fn task_parser() -> impl TypedValueParser<Value = TaskId> {
    let values = TaskId::ALL.map(|t| PossibleValue::new(t.name()).help(t.summary()));
    PossibleValuesParser::new(values).try_map(|name| {
        TaskId::from_name(&name).ok_or_else(|| format!("no built-in task is called `{name}`"))
    })
}

/// `--policy`: one of [`ScriptedPolicy::ALL`]'s names (`random`, `stand`, ...).
pub fn policy_parser() -> impl TypedValueParser<Value = ScriptedPolicy> {
    PossibleValuesParser::new(ScriptedPolicy::ALL.map(ScriptedPolicy::name)).try_map(|name| {
        ScriptedPolicy::from_name(&name)
            .ok_or_else(|| format!("no scripted policy is called `{name}`"))
    })
}

/// Characters of echoed input an error message keeps ([`excerpt`]).
pub const EXCERPT_CHARS: usize = 60;

/// `input` as an error message echoes it: whole when it is short, else its first
/// [`EXCERPT_CHARS`] characters and its length (`"abc…" (10485760 bytes)`), so that a 10 MB
/// value or line never reaches the terminal whole. Control characters are escaped.
///
/// ```
/// use firmware_sim::cli::excerpt;
///
/// assert_eq!(excerpt("3m"), "3m");
/// let long = "x".repeat(10_000_000);
/// assert_eq!(excerpt(&long), format!("{}… (10000000 bytes)", "x".repeat(60)));
/// ```
pub fn excerpt(input: &str) -> String {
    let escaped = |s: &str| {
        s.chars()
            .flat_map(|c| {
                let e: Vec<char> = if c.is_control() {
                    c.escape_default().collect()
                } else {
                    vec![c]
                };
                e
            })
            .collect::<String>()
    };
    match input.char_indices().nth(EXCERPT_CHARS) {
        None => escaped(input),
        Some((cut, _)) => format!("{}… ({} bytes)", escaped(&input[..cut]), input.len()),
    }
}

/// Characters of one line of an error message [`cut_echoes`] keeps.
pub const LINE_CHARS: usize = 4096;

/// `message` (an error's text, which may quote input: a parser's, clap's, a TOML snippet)
/// with every word longer than an excerpt cut by [`excerpt`], and then every line still
/// longer than [`LINE_CHARS`] (a run of spaces under a caret): what the `isa` binary
/// prints, so that no error reaches the terminal with a 10 MB value in it.
///
/// ```
/// use firmware_sim::cli::cut_echoes;
///
/// let msg = format!("invalid type: string \"{}\", expected usize\nin `hidden`", "x".repeat(1 << 20));
/// let cut = cut_echoes(&msg);
/// assert!(cut.len() < 200, "{cut}");
/// assert!(cut.ends_with("… (1048579 bytes) expected usize\nin `hidden`"), "{cut}");
/// assert_eq!(cut_echoes("line 3: `x` is not a number"), "line 3: `x` is not a number");
/// ```
pub fn cut_echoes(message: &str) -> String {
    let line = |l: &str| {
        let words: Vec<String> = l
            .split(' ')
            .map(|w| {
                // Longer than an excerpt (its characters, the `…` and quotes): not cut twice.
                if w.chars().nth(EXCERPT_CHARS + 4).is_some() {
                    excerpt(w)
                } else {
                    w.to_string()
                }
            })
            .collect();
        let l = words.join(" ");
        if l.chars().nth(LINE_CHARS).is_some() {
            excerpt(&l)
        } else {
            l
        }
    };
    message.split('\n').map(line).collect::<Vec<_>>().join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[arg(long, value_parser = task_parser(), default_value_t = TaskId::M3)]
        task: TaskId,
        #[arg(long, value_parser = policy_parser(), default_value = "random")]
        policy: ScriptedPolicy,
    }

    #[test]
    fn every_task_parses_by_name_and_others_are_refused() {
        for t in TaskId::ALL {
            let cli = Cli::try_parse_from(["x", "--task", t.name()]).unwrap();
            assert_eq!(cli.task, t);
        }
        assert_eq!(Cli::try_parse_from(["x"]).unwrap().task, TaskId::M3);
        let err = Cli::try_parse_from(["x", "--task", "4m"])
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("invalid value '4m'"), "{err}");
        assert!(err.contains("2s_vs_1sc"), "{err}");
        for p in ScriptedPolicy::ALL {
            let cli = Cli::try_parse_from(["x", "--policy", p.name()]).unwrap();
            assert_eq!(cli.policy, p);
        }
        assert!(Cli::try_parse_from(["x", "--policy", "smart"]).is_err());
    }
}
