//! The PPO losses as candle tensor expressions: the reference the fused kernel
//! (`host_trainer::fused`) is checked against in `tests/fused.rs`, itself checked against
//! NumPy in `tests/ppo.rs`. Test code only: training runs the fused kernel.

#![allow(dead_code)] // each test file that includes this module uses part of it

use anyhow::{bail, Result};
use candle_core::{DType, Tensor, D};
use host_trainer::kernel::MASKED_LOGIT;

/// Log-probabilities of a categorical over `logits` `(batch, actions)` with the unavailable
/// actions (`avail` 0.0, same shape, 1.0 for available) masked out. A row with no available
/// action at all is uniform over every action.
pub fn masked_log_softmax(logits: &Tensor, avail: &Tensor) -> Result<Tensor> {
    let penalty = ((avail - 1.0)? * -MASKED_LOGIT)?;
    let masked = (logits + penalty)?;
    Ok(candle_nn::ops::log_softmax(&masked, D::Minus1)?)
}

/// `log pi(a)` for each row's action: `log_probs` `(batch, actions)`, `actions` `(batch,)`
/// as `u32`; returns `(batch,)`.
pub fn log_prob_of(log_probs: &Tensor, actions: &Tensor) -> Result<Tensor> {
    let idx = actions.to_dtype(DType::U32)?.unsqueeze(1)?;
    Ok(log_probs.gather(&idx, 1)?.squeeze(1)?)
}

/// Entropy of each row, over the available actions only: `(batch,)`.
pub fn entropy(log_probs: &Tensor, avail: &Tensor) -> Result<Tensor> {
    let p = log_probs.exp()?;
    Ok((p * log_probs)?.mul(avail)?.sum(D::Minus1)?.neg()?)
}

/// Mean of `x` over the entries where `valid` (same shape, 1.0 or 0.0) is 1.
pub fn masked_mean(x: &Tensor, valid: &Tensor) -> Result<Tensor> {
    let n = valid.sum_all()?.to_scalar::<f32>()?;
    if n <= 0.0 {
        bail!("masked_mean: no valid entries");
    }
    Ok((x.mul(valid)?.sum_all()? / n as f64)?)
}

/// The clipped surrogate policy loss, with the statistics CleanRL logs.
#[derive(Debug)]
pub struct PolicyLoss {
    /// `-mean(min(ratio * A, clip(ratio, 1 - eps, 1 + eps) * A))` over valid steps.
    pub loss: Tensor,
    /// Share of valid steps whose ratio left `[1 - eps, 1 + eps]` (`losses/clipfrac`).
    pub clipfrac: f32,
    /// `mean((ratio - 1) - log ratio)` (`losses/approx_kl`, the low-variance estimator).
    pub approx_kl: f32,
}

/// PPO's clipped policy loss. All tensors are `(batch,)`; `valid` is 1.0 for real steps.
pub fn policy_loss(
    new_log_prob: &Tensor,
    old_log_prob: &Tensor,
    advantages: &Tensor,
    valid: &Tensor,
    clip_coef: f64,
) -> Result<PolicyLoss> {
    let log_ratio = (new_log_prob - old_log_prob)?;
    let ratio = log_ratio.exp()?;
    let surr1 = (&ratio * advantages)?;
    let surr2 = (ratio.clamp(1.0 - clip_coef, 1.0 + clip_coef)? * advantages)?;
    let loss = masked_mean(&surr1.minimum(&surr2)?, valid)?.neg()?;
    let clipped = ((&ratio - 1.0)?.abs()?.gt(clip_coef)?).to_dtype(DType::F32)?;
    let clipfrac = masked_mean(&clipped, valid)?.to_scalar::<f32>()?;
    let kl = ((&ratio - 1.0)? - &log_ratio)?;
    let approx_kl = masked_mean(&kl, valid)?.to_scalar::<f32>()?;
    Ok(PolicyLoss {
        loss,
        clipfrac,
        approx_kl,
    })
}

/// PPO's clipped value loss `0.5 * mean(max((v - R)^2, (v_clip - R)^2))` with
/// `v_clip = v_old + clip(v - v_old, -eps, eps)`, over valid steps (all `(batch,)`, in
/// normalised units).
pub fn value_loss(
    values: &Tensor,
    old_values: &Tensor,
    returns: &Tensor,
    valid: &Tensor,
    clip_coef: f64,
) -> Result<Tensor> {
    let unclipped = (values - returns)?.sqr()?;
    let v_clip = (old_values + (values - old_values)?.clamp(-clip_coef, clip_coef)?)?;
    let clipped = (v_clip - returns)?.sqr()?;
    Ok((masked_mean(&unclipped.maximum(&clipped)?, valid)? * 0.5)?)
}
