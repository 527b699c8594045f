//! The int8 agent's checks of a policy file before it starts, and the log line of a refusal
//! (shared by `agent-int8` and `refusals-int8`).

use defmt_semihosting as _;
use isa_core::policy::quant::QuantFile;
use isa_core::policy::PolicyError;
use isa_core::task::TaskId;

/// What a policy file must be for this image to start: parsed (version 3, checksum right),
/// trained on `task`, with no more than `max_hidden` units. Returns the file, or the reason it
/// is refused.
pub fn accept(bytes: &[u8], task: TaskId, max_hidden: usize) -> Result<QuantFile<'_>, PolicyError> {
    let file = QuantFile::parse(bytes)?;
    let h = *file.header();
    if h.task != task {
        return Err(PolicyError::WrongTask {
            expected: task.into(),
            found: h.task,
        });
    }
    if h.hidden > max_hidden {
        return Err(PolicyError::Capacity {
            what: "hidden size",
            got: h.hidden,
            max: max_hidden,
        });
    }
    Ok(file)
}

/// Logs why a policy was refused, through defmt (the refusals this image meets spelled out;
/// any other by the error's `defmt::Format`, its variant and fields).
pub fn log_refusal(e: &PolicyError) {
    match *e {
        PolicyError::NotQuantized(v) => defmt::error!(
            "agent-int8: refused: policy file version {=u16} holds an f32 network; this agent runs only int8 policies (version 3)",
            v
        ),
        PolicyError::WrongTask { expected, found } => defmt::error!(
            "agent-int8: refused: policy was trained on {=str}, not {=str}",
            found.name(),
            expected.name()
        ),
        PolicyError::Capacity { what, got, max } => defmt::error!(
            "agent-int8: refused: policy {=str} is {=usize}, this build holds at most {=usize}",
            what,
            got,
            max
        ),
        _ => defmt::error!("agent-int8: refused: the policy file is damaged or not a policy: {}", e),
    }
}
