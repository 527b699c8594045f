//! PPO's objective for one network over a whole update batch as a single candle op
//! ([`objective`]), forward and backward, computed by [`crate::kernel`].
//!
//! The op's input is the network's parameters, concatenated into one flat vector (so that the
//! gradient reaches every `Var` through candle's `cat`); its output is the scalar loss. The
//! batch (inputs, actions, availability, advantages, targets) is fixed data carried by the op.
//! Since its output is a scalar that is always differentiated, the forward pass computes the
//! gradient at once (one pass forward, one back-propagation through time) and the backward
//! pass only scales it by the incoming gradient.
//!
//! Measured against candle's autograd through primitive steps, this is the difference between
//! 150+ tensor operations per time step and one op per epoch (`cargo bench -p host-trainer
//! --bench ppo`); `tests/net.rs` checks that both give the same loss and gradients.

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use isa_core::env::ActionMask;

use crate::kernel::{self, ActorStats, Batch, Dims, Tape, Targets};

/// Which loss the op computes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Loss {
    /// `policy_loss - ent_coef * entropy` over the actor's logits.
    Actor {
        /// Actions per agent (at most [`ActionMask::CAPACITY`]).
        n_actions: usize,
        /// Ratio clip.
        clip: f32,
        /// Entropy bonus weight.
        ent_coef: f32,
    },
    /// The clipped value loss over the critic's values.
    Critic {
        /// Value clip.
        clip: f32,
    },
}

/// One update's batch, shared by every epoch and by both networks.
#[derive(Debug)]
pub struct UpdateBatch {
    /// The inputs.
    pub batch: Batch,
    /// What the losses compare against.
    pub targets: Targets,
}

/// Buffers of one network's op, kept between epochs and updates, and what the last forward
/// pass measured.
#[derive(Debug, Default)]
pub struct Workspace {
    tape: Tape,
    grad: Vec<f32>,
    /// The last loss.
    pub loss: f64,
    /// The parts of the last actor loss.
    pub actor: ActorStats,
}

struct Objective {
    dims: Dims,
    loss: Loss,
    data: Arc<UpdateBatch>,
    work: Arc<Mutex<Workspace>>,
    /// The gradient this application's forward pass computed (its own, so that a later
    /// application on the same workspace cannot change it).
    grad: Mutex<Vec<f32>>,
}

fn lock(work: &Mutex<Workspace>) -> candle_core::Result<std::sync::MutexGuard<'_, Workspace>> {
    work.lock()
        .map_err(|_| candle_core::Error::Msg("ppo objective: a workspace lock was poisoned".into()))
}

impl CustomOp1 for Objective {
    fn name(&self) -> &'static str {
        "ppo-objective"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let all = s.as_slice::<f32>()?;
        let p = match l.contiguous_offsets() {
            Some((start, end)) => &all[start..end],
            None => candle_core::bail!("ppo objective: the parameters must be contiguous"),
        };
        if p.len() != self.dims.param_count() {
            candle_core::bail!(
                "ppo objective: {} parameters given, the network {:?} has {}",
                p.len(),
                self.dims,
                self.dims.param_count()
            );
        }
        let data = &*self.data;
        let mut w = lock(&self.work)?;
        let w = &mut *w;
        kernel::forward(self.dims, p, &data.batch, &mut w.tape);
        w.loss = match self.loss {
            Loss::Actor {
                n_actions,
                clip,
                ent_coef,
            } => {
                let (loss, stats) = kernel::actor_loss(
                    &data.batch,
                    n_actions,
                    &data.targets,
                    clip,
                    ent_coef,
                    &mut w.tape,
                );
                w.actor = stats;
                loss
            }
            Loss::Critic { clip } => {
                kernel::critic_loss(&data.batch, &data.targets, clip, &mut w.tape)
            }
        };
        w.grad.resize(p.len(), 0.0);
        kernel::backward(self.dims, p, &data.batch, &mut w.tape, &mut w.grad);
        let mut mine = self
            .grad
            .lock()
            .map_err(|_| candle_core::Error::Msg("ppo objective: a lock was poisoned".into()))?;
        mine.clear();
        mine.extend_from_slice(&w.grad);
        Ok((CpuStorage::F32(vec![w.loss as f32]), Shape::from(())))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let grad = self
            .grad
            .lock()
            .map_err(|_| candle_core::Error::Msg("ppo objective: a lock was poisoned".into()))?
            .clone();
        let grad = Tensor::from_vec(grad, arg.shape(), arg.device())?;
        Ok(Some(grad.broadcast_mul(grad_res)?))
    }
}

/// The loss of the network with shape `dims` and flat parameters `params` (see
/// [`Dims::params`]) on `data`, as a differentiable scalar. `work` keeps the buffers and
/// receives the loss's parts.
pub fn objective(
    params: &Tensor,
    dims: Dims,
    loss: Loss,
    data: &Arc<UpdateBatch>,
    work: &Arc<Mutex<Workspace>>,
) -> candle_core::Result<Tensor> {
    if let Loss::Actor { n_actions, .. } = loss {
        if n_actions == 0 || n_actions > ActionMask::CAPACITY || n_actions != dims.output {
            candle_core::bail!(
                "ppo objective: {n_actions} actions for a network with {} outputs (1 to {})",
                dims.output,
                ActionMask::CAPACITY
            );
        }
    } else if dims.output != 1 {
        candle_core::bail!("ppo objective: a critic has 1 output, not {}", dims.output);
    }
    if data.batch.input != dims.input {
        candle_core::bail!(
            "ppo objective: the batch has {} input features, the network {}",
            data.batch.input,
            dims.input
        );
    }
    params.apply_op1(Objective {
        dims,
        loss,
        data: data.clone(),
        work: work.clone(),
        grad: Mutex::new(Vec::new()),
    })
}
