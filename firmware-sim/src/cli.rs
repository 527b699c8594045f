//! Command-line adapters of isa-core's types (clap's traits cannot be implemented on a
//! foreign type): the `--task` parser both binaries (`firmware-sim`, `isa`) use, so that
//! [`TaskId`] stays the one list of the built-in tasks, and the `--policy` parser of
//! [`ScriptedPolicy`].

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use isa_core::scripted::ScriptedPolicy;
use isa_core::task::TaskId;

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
