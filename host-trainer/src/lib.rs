//! The host side of ISA: the `isa` command's building blocks.
//!
//! The layers, from the bottom up (a module uses only the ones above it in this list, and
//! isa-core):
//!
//! - [`error`]: the library's [`Error`] and [`Result`];
//! - [`task`]: the built-in tasks, their presets and readable names;
//! - [`atomic`]: whole-file writes that never leave a partial file;
//! - [`weights`]: the policy safetensors files, written with a checksum and read with it and
//!   every value checked finite;
//! - [`input`]: the network input layout of every agent;
//! - [`kernel`]: the fused recurrent network's forward and backward passes, as named stages
//!   each with its portable and its register-tiled (AVX2 and FMA) body;
//! - [`net`]: the recurrent actor and critic on candle;
//! - [`fused`]: the PPO objective as one candle op per network, over [`kernel`];
//! - [`adam`]: candle-nn's `AdamW` update with its state exposed (for checkpoints);
//! - [`ppo`]: GAE, value normalisation and the IPPO learner;
//! - [`scope`]: the influence-scope phase (data collection on the host, every computation in
//!   isa-core) and its report;
//! - [`heatmap`]: the score heat maps (the paper's Fig. 4a/4b);
//! - [`config`]: the training configuration, its presets and its checks;
//! - [`qmix`]: the QMIX baseline's maths, mixer, replay buffer and learner (pymarl2's);
//! - [`train`]: Algorithm 1 (`isa train`, `isa bench`), its run directory and checkpoints;
//! - [`seeds`]: one configuration over several seeds into one folder;
//! - [`export`]: a trained run's policy as an `.isa` file;
//! - [`eval`]: greedy episodes of a saved policy;
//! - [`explain`]: one episode's credit log and its goal's decomposition;
//! - [`render`]: a skirmish episode drawn as a GIF or a PNG strip;
//! - [`plot`]: learning curves over seeds;
//! - [`replay`]: stepping a task from JSON lines;
//! - [`scenario_file`]: `--scenario FILE`, a skirmish scenario read from a file;
//! - [`scripted`]: the core's scripted team policies played and reported (`isa scripted`);
//! - [`rliable`]: rliable's aggregate metrics and stratified-bootstrap intervals;
//! - [`tensorboard`]: a run's metrics as a TensorBoard event file;
//! - [`sweep`]: tasks x methods x seeds from a TOML file, here or as a Slurm job array;
//! - [`report`]: a sweep's tables, curves, aggregate metrics and marl-eval JSON.

pub mod adam;
pub mod atomic;
pub mod config;
pub mod efficiency;
pub mod error;
pub mod eval;
pub mod explain;
pub mod export;
pub mod fused;
pub mod heatmap;
pub mod input;
pub mod kernel;
pub mod lock;
pub mod memory;
pub mod net;
pub mod plot;
pub mod ppo;
pub mod qmix;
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
pub mod weights;

pub use error::{Error, Result};
