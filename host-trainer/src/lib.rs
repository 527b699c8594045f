//! The host side of ISA: the `isa` command's building blocks.
//!
//! - [`adam`]: candle-nn's `AdamW` update with its state exposed (for checkpoints);
//! - [`task`]: the built-in tasks, their presets and readable names;
//! - [`scope`]: the influence-scope phase (data collection on the host, every computation in
//!   isa-core) and its report;
//! - [`heatmap`]: the score heat maps (the paper's Fig. 4a/4b);
//! - [`replay`]: stepping a task from JSON lines;
//! - [`export`]: a trained run's policy as an `.isa` file;
//! - [`eval`]: greedy episodes of a saved policy;
//! - [`plot`]: learning curves over seeds;
//! - [`explain`]: one episode's credit log and its goal's decomposition;
//! - [`seeds`]: one configuration over several seeds into one folder;
//! - [`render`]: a skirmish episode drawn as a GIF or a PNG strip;
//! - [`scripted`]: the core's scripted team policies played and reported (`isa scripted`);
//! - [`scenario_file`]: `--scenario FILE`, a skirmish scenario read from a file;
//! - [`sweep`]: tasks x methods x seeds from a TOML file, here or as a Slurm job array;
//! - [`report`]: a sweep's tables, curves, aggregate metrics and marl-eval JSON;
//! - [`rliable`]: rliable's aggregate metrics and stratified-bootstrap intervals;
//! - [`tensorboard`]: a run's metrics as a TensorBoard event file;
//! - [`error`]: the library's [`Error`] and [`Result`].

pub mod adam;
pub mod config;
pub mod error;
pub mod eval;
pub mod explain;
pub mod export;
pub mod fused;
pub mod heatmap;
pub mod kernel;
pub mod net;
pub mod plot;
pub mod ppo;
pub mod render;
pub mod replay;
pub mod report;
pub mod rliable;
pub mod scenario_file;
pub mod scope;
pub mod scripted;
pub mod seeds;
pub mod sweep;
pub mod task;
pub mod tensorboard;
pub mod train;

pub use error::{Error, Result};
