//! The library's error type: [`Error`], with a [`Result`] alias, the crate-internal `bail!`
//! and `err!` macros and the [`Context`] extension trait (anyhow's API, over a `thiserror`
//! enum).
//!
//! An error's `Display` is its whole chain, outermost first and joined by `": "` (what
//! `anyhow`'s `{:#}` prints), and `source()` is always `None`: so `err.to_string()`, and an
//! `anyhow::Error` made from it (`{}` or `{:#}`), print every level exactly once.
//!
//! ```
//! use host_trainer::error::{Context, Error};
//!
//! let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
//! let err = Err::<(), _>(io).context("reading run/config.toml").unwrap_err();
//! assert_eq!(err.to_string(), "reading run/config.toml: no such file");
//! let edge = anyhow::Error::from(err);
//! assert_eq!(format!("{edge:#}"), "reading run/config.toml: no such file");
//! ```

use std::fmt::{self, Display};

/// `std::result::Result` with the library's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything the library's fallible operations can fail with.
///
/// The foreign variants hold the error they were made from (match on them, or use
/// [`Error::is_broken_pipe`]); [`Error::Message`] is what the library itself says, and
/// [`Error::Context`] puts a sentence naming the operation in front of another error.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A candle operation failed (shapes, devices, safetensors I/O).
    #[error("{}", Chain(.0))]
    Candle(candle_core::Error),
    /// Reading or writing a file, a pipe or a stream failed.
    #[error("{}", Chain(.0))]
    Io(std::io::Error),
    /// A number does not parse.
    #[error("{}", Chain(.0))]
    ParseInt(std::num::ParseIntError),
    /// A JSON document does not parse, or a value does not serialise.
    #[error("{}", Chain(.0))]
    Json(serde_json::Error),
    /// A TOML document does not parse into the expected type.
    #[error("{}", Chain(.0))]
    TomlDe(toml::de::Error),
    /// A value does not serialise to TOML.
    #[error("{}", Chain(.0))]
    TomlSer(toml::ser::Error),
    /// A safetensors file does not parse.
    #[error("{}", Chain(.0))]
    SafeTensors(safetensors::SafeTensorError),
    /// An isa-core operation failed (one of its error types, boxed: downcast to it).
    #[error("{}", Chain(&**.0))]
    Core(Box<dyn std::error::Error + Send + Sync + 'static>),
    /// Drawing or writing a picture (plotters) failed: the drawing error's message.
    #[error("{0}")]
    Draw(String),
    /// What the library says (`bail!`, `err!`, [`Context`] on an `Option`).
    #[error("{0}")]
    Message(String),
    /// `inner`, with `context` (the operation that failed) in front: `"{context}: {inner}"`.
    #[error("{context}: {inner}")]
    Context {
        /// The operation that failed.
        context: String,
        /// Why it failed.
        inner: Box<Error>,
    },
}

impl Error {
    /// An [`Error::Message`] with the text `msg`.
    pub fn msg(msg: impl Display) -> Self {
        Self::Message(msg.to_string())
    }

    /// An [`Error::Draw`] from a plotters error (its message and causes, by `Display`), for
    /// the errors plotters does not name (the bitmap backend's).
    pub fn draw(e: &(dyn std::error::Error + 'static)) -> Self {
        Self::Draw(Chain(e).to_string())
    }

    /// `self` with `context` in front.
    pub fn context(self, context: impl Display) -> Self {
        Self::Context {
            context: context.to_string(),
            inner: Box::new(self),
        }
    }

    /// The innermost error of a chain of [`Error::Context`]s.
    pub fn root(&self) -> &Error {
        let mut e = self;
        while let Self::Context { inner, .. } = e {
            e = inner;
        }
        e
    }

    /// Whether the error comes from writing to a closed pipe (`isa scope | head`), which
    /// the command treats as a quiet end rather than a failure.
    pub fn is_broken_pipe(&self) -> bool {
        let io = match self.root() {
            Self::Io(io) => Some(io),
            Self::Candle(candle_core::Error::Io(io)) => Some(io),
            _ => None,
        };
        io.is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    }
}

// The echo cutters live in firmware-sim's `cli` (both binaries print through them; isa-core,
// no_std, bounds its own echoes), re-exported here for the library's errors.
pub use firmware_sim::cli::{cut_echoes, excerpt, EXCERPT_CHARS, LINE_CHARS};

/// Displays an error and then its `source()` chain, joined by `": "` (as `anyhow`'s `{:#}`
/// does), so that a foreign error's causes stay in the message.
struct Chain<'a>(&'a (dyn std::error::Error + 'static));

impl Display for Chain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)?;
        let mut source = self.0.source();
        while let Some(s) = source {
            write!(f, ": {s}")?;
            source = s.source();
        }
        Ok(())
    }
}

macro_rules! from_foreign {
    ($($variant:ident($ty:ty)),* $(,)?) => {$(
        impl From<$ty> for Error {
            fn from(e: $ty) -> Self {
                Self::$variant(e)
            }
        }
    )*};
}

from_foreign!(
    Candle(candle_core::Error),
    Io(std::io::Error),
    ParseInt(std::num::ParseIntError),
    Json(serde_json::Error),
    TomlDe(toml::de::Error),
    TomlSer(toml::ser::Error),
    SafeTensors(safetensors::SafeTensorError),
);

macro_rules! from_core {
    ($($ty:ty),* $(,)?) => {$(
        impl From<$ty> for Error {
            fn from(e: $ty) -> Self {
                Self::Core(Box::new(e))
            }
        }
    )*};
}

from_core!(
    isa_core::LenMismatch,
    isa_core::counter::CounterError,
    isa_core::counter::CounterFull,
    isa_core::counter::QuantizeError,
    isa_core::env::StepError,
    isa_core::goal::GoalError,
    isa_core::goal_buffer::DimsTooLarge,
    isa_core::goal_buffer::GoalBufferError,
    isa_core::grid::GridError,
    isa_core::mi::BinError,
    isa_core::mi::HistogramError,
    isa_core::mi::MiError,
    isa_core::mi::RolloutError,
    isa_core::policy::PolicyError,
    isa_core::scope::DimOutOfRange,
    isa_core::scope::ProjectError,
    isa_core::scope::ScopeError,
    isa_core::scripted::ScriptedError,
    isa_core::skirmish::ScenarioError,
    isa_core::task::BuildError,
);

impl<E> From<plotters::drawing::DrawingAreaErrorKind<E>> for Error
where
    E: std::error::Error + Send + Sync + 'static,
{
    fn from(e: plotters::drawing::DrawingAreaErrorKind<E>) -> Self {
        Self::draw(&e)
    }
}

/// anyhow's `context` and `with_context`, on a `Result` whose error converts into [`Error`]
/// and on an `Option` (whose `None` becomes an [`Error::Message`] of the context).
pub trait Context<T> {
    /// The error, with `context` in front.
    fn context<C: Display>(self, context: C) -> Result<T>;

    /// The error, with the context `f` returns in front (`f` runs only on an error).
    fn with_context<C: Display, F: FnOnce() -> C>(self, f: F) -> Result<T>;
}

impl<T, E: Into<Error>> Context<T> for std::result::Result<T, E> {
    fn context<C: Display>(self, context: C) -> Result<T> {
        self.map_err(|e| e.into().context(context))
    }

    fn with_context<C: Display, F: FnOnce() -> C>(self, f: F) -> Result<T> {
        self.map_err(|e| e.into().context(f()))
    }
}

impl<T> Context<T> for Option<T> {
    fn context<C: Display>(self, context: C) -> Result<T> {
        self.ok_or_else(|| Error::msg(context))
    }

    fn with_context<C: Display, F: FnOnce() -> C>(self, f: F) -> Result<T> {
        self.ok_or_else(|| Error::msg(f()))
    }
}

/// An [`Error::Message`] from a format string: `err!("no tensor {name}")` (anyhow's `anyhow!`).
macro_rules! err {
    ($($arg:tt)*) => {
        $crate::error::Error::Message(::std::format!($($arg)*))
    };
}

/// Returns early with an [`Error::Message`] from a format string: `bail!("{x} is empty")`.
macro_rules! bail {
    ($($arg:tt)*) => {
        return ::std::result::Result::Err($crate::error::err!($($arg)*).into())
    };
}

pub(crate) use {bail, err};

#[cfg(test)]
mod tests {
    use super::*;

    fn read(path: &str) -> Result<String> {
        Err(std::io::Error::new(
            std::io::ErrorKind::NotFound,
            "no such file",
        ))
        .with_context(|| format!("reading {path}"))
    }

    #[test]
    fn a_chain_prints_every_level_once() {
        let err = read("run/x.toml")
            .context("loading the configuration")
            .unwrap_err();
        let want = "loading the configuration: reading run/x.toml: no such file";
        assert_eq!(err.to_string(), want);
        assert_eq!(format!("{err:#}"), want);
        assert!(matches!(err.root(), Error::Io(_)), "{err:?}");
        assert!(std::error::Error::source(&err).is_none());

        let edge = anyhow::Error::from(err);
        assert_eq!(format!("{edge:#}"), want);
        assert_eq!(format!("{edge}"), want);
        assert_eq!(edge.chain().count(), 1);
    }

    #[test]
    fn a_foreign_cause_is_printed_once() {
        #[derive(Debug)]
        struct Outer(std::io::Error);
        impl Display for Outer {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("outer")
            }
        }
        impl std::error::Error for Outer {
            fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
                Some(&self.0)
            }
        }
        let inner = std::io::Error::other("innermost");
        let err = Error::from(std::io::Error::other(Outer(inner))).context("ctx");
        assert_eq!(err.to_string(), "ctx: outer: innermost");
        assert_eq!(
            format!("{:#}", anyhow::Error::from(err)),
            "ctx: outer: innermost"
        );
    }

    #[test]
    fn option_context_is_a_message() {
        let err = None::<u8>.context("the goal buffer is empty").unwrap_err();
        assert!(matches!(&err, Error::Message(m) if m == "the goal buffer is empty"));
        let err = None::<u8>
            .with_context(|| format!("seed {}", 3))
            .unwrap_err();
        assert_eq!(err.to_string(), "seed 3");
        assert_eq!(Some(2).context("unused").unwrap_or(0), 2);
    }

    #[test]
    fn bail_and_err_build_messages() {
        fn check(n: usize) -> Result<usize> {
            if n == 0 {
                bail!("--repeats {n}: must be at least 1");
            }
            Err(err!("{n} is too many")).context("checking")
        }
        assert_eq!(
            check(0).unwrap_err().to_string(),
            "--repeats 0: must be at least 1"
        );
        let e = check(2).unwrap_err();
        assert_eq!(e.to_string(), "checking: 2 is too many");
        assert_eq!(
            format!("{:#}", anyhow::Error::from(e)),
            "checking: 2 is too many"
        );
    }

    #[test]
    fn a_closed_pipe_is_recognised_through_context() {
        let pipe = std::io::Error::from(std::io::ErrorKind::BrokenPipe);
        let err = Error::from(pipe)
            .context("writing the report")
            .context("isa scope");
        assert!(err.is_broken_pipe());
        assert!(!err!("broken pipe").is_broken_pipe());
    }
}
