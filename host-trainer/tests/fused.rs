//! The fused PPO objective (one op per network and epoch, hand-written back-propagation
//! through time) against candle's autograd through primitive steps and the reference losses
//! of `ppo.rs`: same outputs, same losses, same gradient for every parameter, on a ragged
//! batch with masked actions and ratios on both sides of the clip.

use std::sync::{Arc, Mutex};

use anyhow::Result;
use candle_core::{Device, Tensor, Var};
use candle_nn::VarMap;
use host_trainer::fused::{
    objective, CellTargets, Chunk, Loss, UpdateBatch, Workspace, CHUNK_SEQUENCES,
};
use host_trainer::kernel::{self, Batch, Dims, Tape};
use host_trainer::net::{NetShape, RecurrentNet};

mod reference;
use isa_core::rng::Rng;
use reference::{entropy, log_prob_of, masked_log_softmax, masked_mean, policy_loss, value_loss};

const INPUT: usize = 6;
const HIDDEN: usize = 5;
/// Sequence lengths, deliberately not sorted.
const LENS: [usize; 6] = [3, 7, 1, 7, 5, 2];

/// A network with every parameter (biases, LayerNorm) randomised, so that every gradient path
/// is exercised.
fn network(output: usize, role: &str, seed: u64) -> Result<(VarMap, RecurrentNet)> {
    let mut varmap = VarMap::new();
    let shape = NetShape {
        input: INPUT,
        hidden: HIDDEN,
        output,
    };
    let net = RecurrentNet::new(
        &mut varmap,
        role,
        shape,
        1.0,
        &mut Rng::new(seed),
        &Device::Cpu,
    )?;
    let mut rng = Rng::new(seed + 100);
    let vars: Vec<(String, Var)> = varmap
        .data()
        .lock()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    for (_, var) in vars {
        let t = var.as_tensor();
        let old = t.flatten_all()?.to_vec1::<f32>()?;
        let new: Vec<f32> = old.iter().map(|&v| v + rng.next_f32() - 0.5).collect();
        var.set(&Tensor::from_vec(new, t.shape(), &Device::Cpu)?)?;
    }
    Ok((varmap, net))
}

/// The test data of one sequence.
struct Seq {
    inputs: Vec<f32>,
    actions: Vec<u32>,
    avail: Vec<f32>,
    old_logp: Vec<f32>,
    adv: Vec<f32>,
    old_v: Vec<f32>,
    ret: Vec<f32>,
}

fn sequences(n_actions: usize, rng: &mut Rng) -> Vec<Seq> {
    sequences_of(&LENS, n_actions, rng)
}

/// Test sequences of the lengths `lens`; the third holds no available action at all.
fn sequences_of(lens: &[usize], n_actions: usize, rng: &mut Rng) -> Vec<Seq> {
    lens.iter()
        .enumerate()
        .map(|(k, &len)| {
            let mut avail = vec![1.0f32; len * n_actions];
            let mut actions = Vec::new();
            for t in 0..len {
                let row = &mut avail[t * n_actions..(t + 1) * n_actions];
                if k == 2 {
                    // A step with no available action at all (the uniform fallback).
                    row.fill(0.0);
                } else {
                    for a in row.iter_mut() {
                        if rng.next_f32() < 0.3 {
                            *a = 0.0;
                        }
                    }
                }
                let a = rng.below(n_actions as u32);
                row[a as usize] = if k == 2 { 0.0 } else { 1.0 };
                actions.push(a);
            }
            Seq {
                inputs: (0..len * INPUT)
                    .map(|_| rng.next_f32() * 4.0 - 2.0)
                    .collect(),
                actions,
                avail,
                old_logp: (0..len).map(|_| -1.0 - rng.next_f32()).collect(),
                adv: (0..len).map(|_| rng.next_f32() * 2.0 - 1.0).collect(),
                old_v: (0..len).map(|_| rng.next_f32() * 2.0 - 1.0).collect(),
                ret: (0..len).map(|_| rng.next_f32() * 2.0 - 1.0).collect(),
            }
        })
        .collect()
}

/// The kernel's batch and targets (longest first).
fn fused_batch(seqs: &[Seq], n_actions: usize) -> Result<Arc<UpdateBatch>> {
    let mut order: Vec<&Seq> = seqs.iter().collect();
    order.sort_by_key(|s| std::cmp::Reverse(s.actions.len()));
    let inputs: Vec<&[f32]> = order.iter().map(|s| s.inputs.as_slice()).collect();
    let mut data = UpdateBatch::empty(INPUT);
    data.refill(INPUT, n_actions, CHUNK_SEQUENCES, &inputs, None)
        .map_err(anyhow::Error::msg)?;
    for (k, s) in order.iter().enumerate() {
        for t in 0..s.actions.len() {
            let cell = CellTargets {
                action: s.actions[t],
                avail: &s.avail[t * n_actions..(t + 1) * n_actions],
                old_log_prob: s.old_logp[t],
                advantage: s.adv[t],
                old_value: s.old_v[t],
                ret: s.ret[t],
            };
            data.set(k, t, cell).map_err(anyhow::Error::msg)?;
        }
    }
    Ok(Arc::new(data))
}

/// The one chunk of a batch of at most [`CHUNK_SEQUENCES`] sequences.
fn only_chunk(data: &UpdateBatch) -> &Chunk {
    assert_eq!(data.chunks().len(), 1, "a batch of one chunk");
    &data.chunks()[0]
}

/// Padded `(B, T, ..)` tensors for the reference, in the given order.
struct Padded {
    x: Tensor,
    actions: Tensor,
    avail: Tensor,
    old_logp: Tensor,
    adv: Tensor,
    old_v: Tensor,
    ret: Tensor,
    valid: Tensor,
}

fn padded(seqs: &[Seq], n_actions: usize) -> Result<Padded> {
    let t = seqs.iter().map(|s| s.actions.len()).max().unwrap_or(0);
    let b = seqs.len();
    let cells = b * t;
    let mut x = vec![0.0f32; cells * INPUT];
    let mut actions = vec![0u32; cells];
    let mut avail = vec![1.0f32; cells * n_actions];
    let (mut old_logp, mut adv, mut old_v, mut ret, mut valid) = (
        vec![0.0f32; cells],
        vec![0.0f32; cells],
        vec![0.0f32; cells],
        vec![0.0f32; cells],
        vec![0.0f32; cells],
    );
    for (k, s) in seqs.iter().enumerate() {
        let len = s.actions.len();
        let base = k * t;
        x[base * INPUT..(base + len) * INPUT].copy_from_slice(&s.inputs);
        actions[base..base + len].copy_from_slice(&s.actions);
        avail[base * n_actions..(base + len) * n_actions].copy_from_slice(&s.avail);
        old_logp[base..base + len].copy_from_slice(&s.old_logp);
        adv[base..base + len].copy_from_slice(&s.adv);
        old_v[base..base + len].copy_from_slice(&s.old_v);
        ret[base..base + len].copy_from_slice(&s.ret);
        valid[base..base + len].fill(1.0);
    }
    let dev = Device::Cpu;
    Ok(Padded {
        x: Tensor::from_vec(x, (b, t, INPUT), &dev)?,
        actions: Tensor::from_vec(actions, cells, &dev)?,
        avail: Tensor::from_vec(avail, (cells, n_actions), &dev)?,
        old_logp: Tensor::from_vec(old_logp, cells, &dev)?,
        adv: Tensor::from_vec(adv, cells, &dev)?,
        old_v: Tensor::from_vec(old_v, cells, &dev)?,
        ret: Tensor::from_vec(ret, cells, &dev)?,
        valid: Tensor::from_vec(valid, cells, &dev)?,
    })
}

/// The reference actor objective over `seqs` (candle's autograd through primitive steps):
/// the loss, its gradients, the policy loss's parts and the mean entropy.
fn reference_actor(
    net: &RecurrentNet,
    seqs: &[Seq],
    n_actions: usize,
    clip: f64,
    ent_coef: f64,
) -> Result<(
    Tensor,
    candle_core::backprop::GradStore,
    reference::PolicyLoss,
    Tensor,
)> {
    let p = padded(seqs, n_actions)?;
    let cells = p.valid.elem_count();
    let logits = net.unroll_stepwise(&p.x)?.reshape((cells, n_actions))?;
    let log_probs = masked_log_softmax(&logits, &p.avail)?;
    let new_logp = log_prob_of(&log_probs, &p.actions)?;
    let ent = masked_mean(&entropy(&log_probs, &p.avail)?, &p.valid)?;
    let pl = policy_loss(&new_logp, &p.old_logp, &p.adv, &p.valid, clip)?;
    let loss = (&pl.loss - (&ent * ent_coef)?)?;
    let grads = loss.backward()?;
    Ok((loss, grads, pl, ent))
}

/// Every parameter's gradient from the reference and from the fused op agree.
fn assert_same_gradients(
    varmap: &VarMap,
    reference: &candle_core::backprop::GradStore,
    fused: &candle_core::backprop::GradStore,
) -> Result<()> {
    for (name, var) in varmap.data().lock().unwrap().iter() {
        let a = fused
            .get(var.as_tensor())
            .unwrap_or_else(|| panic!("{name}: no fused gradient"));
        let b = reference
            .get(var.as_tensor())
            .unwrap_or_else(|| panic!("{name}: no reference gradient"));
        let scale = b.abs()?.max_all()?.to_scalar::<f32>()?;
        assert!(scale > 1e-6, "{name}: the reference gradient vanishes");
        let diff = (a - b)?.abs()?.max_all()?.to_scalar::<f32>()?;
        assert!(
            diff <= 2e-4 * scale.max(1.0),
            "{name}: gradients differ by {diff} (scale {scale})"
        );
    }
    Ok(())
}

#[test]
fn actor_objective_matches_autograd_through_steps() -> Result<()> {
    let n_actions = 4;
    let (varmap, net) = network(n_actions, "actor", 3)?;
    let mut rng = Rng::new(5);
    let mut seqs = sequences(n_actions, &mut rng);
    let (clip, ent_coef) = (0.2, 0.05);
    // Old log-probabilities within +-0.4 of the current ones, so that ratios fall inside
    // the clip range and outside it on either side.
    let p = padded(&seqs, n_actions)?;
    let cells = p.valid.elem_count();
    let t_max = cells / seqs.len();
    let current = log_prob_of(
        &masked_log_softmax(
            &net.unroll_stepwise(&p.x)?.reshape((cells, n_actions))?,
            &p.avail,
        )?,
        &p.actions,
    )?
    .to_vec1::<f32>()?;
    for (k, s) in seqs.iter_mut().enumerate() {
        for (t, old) in s.old_logp.iter_mut().enumerate() {
            *old = current[k * t_max + t] + 0.8 * rng.next_f32() - 0.4;
        }
    }
    let (reference, g_ref, pl, ent) = reference_actor(&net, &seqs, n_actions, clip, ent_coef)?;

    let data = fused_batch(&seqs, n_actions)?;
    let work = Arc::new(Mutex::new(Workspace::default()));
    let loss = Loss::Actor {
        n_actions,
        clip: clip as f32,
        ent_coef: ent_coef as f32,
    };
    let fused = objective(&net.flat_parameters()?, net.dims(), loss, &data, &work, 1)?;
    let g_fused = fused.backward()?;

    let (r, f) = (reference.to_scalar::<f32>()?, fused.to_scalar::<f32>()?);
    assert!((r - f).abs() < 1e-5, "loss {f}, reference {r}");
    let stats = work.lock().unwrap().actor;
    let clipfrac = stats.clipfrac as f32;
    assert!((clipfrac - pl.clipfrac).abs() < 1e-6, "clipfrac {clipfrac}");
    assert!(
        clipfrac > 0.1 && clipfrac < 0.9,
        "both sides of the clip: {clipfrac}"
    );
    assert!(
        (stats.approx_kl as f32 - pl.approx_kl).abs() < 1e-5,
        "approx_kl {} vs {}",
        stats.approx_kl,
        pl.approx_kl
    );
    assert!((stats.entropy as f32 - ent.to_scalar::<f32>()?).abs() < 1e-5);
    assert_same_gradients(&varmap, &g_ref, &g_fused)
}

#[test]
fn critic_objective_matches_autograd_through_steps() -> Result<()> {
    let (varmap, net) = network(1, "critic", 4)?;
    let mut rng = Rng::new(6);
    let seqs = sequences(3, &mut rng);
    let clip = 0.2;

    let p = padded(&seqs, 3)?;
    let values = net.unroll_stepwise(&p.x)?.flatten_all()?;
    let reference = value_loss(&values, &p.old_v, &p.ret, &p.valid, clip)?;
    let g_ref = reference.backward()?;

    let data = fused_batch(&seqs, 3)?;
    let work = Arc::new(Mutex::new(Workspace::default()));
    let loss = Loss::Critic { clip: clip as f32 };
    let fused = objective(&net.flat_parameters()?, net.dims(), loss, &data, &work, 1)?;
    let g_fused = fused.backward()?;
    let (r, f) = (reference.to_scalar::<f32>()?, fused.to_scalar::<f32>()?);
    assert!(
        (r - f).abs() < 1e-5 * r.abs().max(1.0),
        "loss {f}, reference {r}"
    );
    assert_same_gradients(&varmap, &g_ref, &g_fused)
}

#[test]
fn kernel_outputs_match_the_stepwise_network() -> Result<()> {
    let (_varmap, net) = network(3, "actor", 7)?;
    let mut rng = Rng::new(8);
    let seqs = sequences(3, &mut rng);
    let data = fused_batch(&seqs, 3)?;
    let chunk = only_chunk(&data);
    let params = net.flat_parameters()?.to_vec1::<f32>()?;
    let mut tape = Tape::default();
    kernel::forward(net.dims(), &params, &chunk.batch, &mut tape);
    let reference = net
        .unroll_stepwise(&padded(&seqs, 3)?.x)?
        .to_vec3::<f32>()?;
    // The kernel's sequence k is the k-th longest (a stable sort).
    let mut order: Vec<usize> = (0..LENS.len()).collect();
    order.sort_by_key(|&k| std::cmp::Reverse(LENS[k]));
    let b = chunk.batch.b;
    for (k, &orig) in order.iter().enumerate() {
        for (t, want) in reference[orig].iter().take(LENS[orig]).enumerate() {
            for (o, &want) in want.iter().enumerate() {
                let got = tape.out[(t * 3 + o) * b + k];
                assert!(
                    (got - want).abs() < 1e-5,
                    "seq {orig} step {t}: {got} vs {want}"
                );
            }
        }
    }
    Ok(())
}

/// The portable compilation (the only one on CPUs without AVX2 and FMA) and the one this CPU
/// dispatches to agree.
#[test]
fn portable_and_dispatched_passes_agree() -> Result<()> {
    let (_varmap, net) = network(3, "actor", 11)?;
    let seqs = sequences(3, &mut Rng::new(12));
    let data = fused_batch(&seqs, 3)?;
    let chunk = only_chunk(&data);
    let (dims, params) = (net.dims(), net.flat_parameters()?.to_vec1::<f32>()?);
    let mut grads = Vec::new();
    let mut outs = Vec::new();
    for portable in [false, true] {
        let mut tape = Tape::default();
        let mut grad = vec![0.0f32; dims.param_count()];
        if portable {
            kernel::forward_portable(dims, &params, &chunk.batch, &mut tape);
        } else {
            kernel::forward(dims, &params, &chunk.batch, &mut tape);
        }
        tape.dout = tape.out.iter().map(|&y| y - 0.3).collect();
        if portable {
            kernel::backward_portable(dims, &params, &chunk.batch, &mut tape, &mut grad);
        } else {
            kernel::backward(dims, &params, &chunk.batch, &mut tape, &mut grad);
        }
        outs.push(tape.out.clone());
        grads.push(grad);
    }
    for (a, b) in outs[0].iter().zip(&outs[1]) {
        assert!((a - b).abs() < 1e-5, "outputs {a} vs {b}");
    }
    let scale = grads[1].iter().fold(0.0f32, |m, g| m.max(g.abs()));
    assert!(scale > 1e-3);
    for (a, b) in grads[0].iter().zip(&grads[1]) {
        assert!((a - b).abs() < 1e-4 * scale, "gradients {a} vs {b}");
    }
    Ok(())
}

/// The same at a skirmish's width (H = 64, 42 inputs, 9 actions) on a ragged batch of 70
/// sequences, so that the dispatched passes' products run whole register tiles and partial
/// ones in both dimensions, the dispatched one after an earlier pass on the same tape.
#[test]
fn portable_and_dispatched_passes_agree_at_hidden_64() -> Result<()> {
    let dims = Dims {
        input: 42,
        hidden: 64,
        output: 9,
    };
    let mut rng = Rng::new(13);
    let params: Vec<f32> = (0..dims.param_count())
        .map(|_| (rng.next_f32() - 0.5) * 0.4)
        .collect();
    let mut lens: Vec<usize> = (0..70).map(|k| 1 + (k * 7) % 23).collect();
    lens.sort_by_key(|&l| std::cmp::Reverse(l));
    let seqs: Vec<Vec<f32>> = lens
        .iter()
        .map(|&len| {
            (0..len * dims.input)
                .map(|_| rng.next_f32() * 4.0 - 2.0)
                .collect()
        })
        .collect();
    let inputs: Vec<&[f32]> = seqs.iter().map(|s| s.as_slice()).collect();
    let batch = Batch::new(dims.input, &inputs).map_err(anyhow::Error::msg)?;
    let mut grads = Vec::new();
    let mut outs = Vec::new();
    // The dispatched passes on a reused tape (after a pass with other gradients, as the
    // learner reuses it from epoch to epoch), on a fresh one, then the portable passes.
    for (reused, portable) in [(true, false), (false, false), (false, true)] {
        let mut tape = Tape::default();
        let mut grad = vec![0.0f32; dims.param_count()];
        if reused {
            kernel::forward(dims, &params, &batch, &mut tape);
            tape.dout = tape.out.iter().map(|&y| 3.0 * y + 1.0).collect();
            kernel::backward(dims, &params, &batch, &mut tape, &mut grad);
        }
        if portable {
            kernel::forward_portable(dims, &params, &batch, &mut tape);
        } else {
            kernel::forward(dims, &params, &batch, &mut tape);
        }
        // A gradient at every valid output (padded cells hold zero, as the losses write).
        tape.dout = vec![0.0; tape.out.len()];
        for t in 0..batch.t {
            for o in 0..dims.output {
                for q in 0..batch.active[t] {
                    let at = (t * dims.output + o) * batch.b + q;
                    tape.dout[at] = tape.out[at] - 0.3;
                }
            }
        }
        if portable {
            kernel::backward_portable(dims, &params, &batch, &mut tape, &mut grad);
        } else {
            kernel::backward(dims, &params, &batch, &mut tape, &mut grad);
        }
        let mut valid = Vec::new();
        for t in 0..batch.t {
            for o in 0..dims.output {
                for q in 0..batch.active[t] {
                    valid.push(tape.out[(t * dims.output + o) * batch.b + q]);
                }
            }
        }
        outs.push(valid);
        grads.push(grad);
    }
    assert_eq!(outs[0], outs[1], "a reused tape changes the outputs");
    for (k, (a, b)) in grads[0].iter().zip(&grads[1]).enumerate() {
        assert_eq!(
            a.to_bits(),
            b.to_bits(),
            "a reused tape changes gradient {k}"
        );
    }
    for (a, b) in outs[1].iter().zip(&outs[2]) {
        assert!((a - b).abs() < 1e-5, "outputs {a} vs {b}");
    }
    let scale = grads[2].iter().fold(0.0f32, |m, g| m.max(g.abs()));
    assert!(scale > 1e-3);
    for (k, (a, b)) in grads[1].iter().zip(&grads[2]).enumerate() {
        assert!((a - b).abs() < 1e-4 * scale, "gradient {k}: {a} vs {b}");
    }
    Ok(())
}

/// Runs `loss` on each `(batch, threads)` in turn on one reused workspace and checks each
/// against a fresh workspace on one thread: the same loss and gradient, bit for bit.
fn reused_matches_fresh(
    varmap: &VarMap,
    net: &RecurrentNet,
    loss: Loss,
    runs: &[(&Arc<UpdateBatch>, usize)],
) -> Result<()> {
    let params = net.flat_parameters()?;
    let reused = Arc::new(Mutex::new(Workspace::default()));
    for &(data, threads) in runs {
        let a = objective(&params, net.dims(), loss, data, &reused, threads)?;
        let b = objective(&params, net.dims(), loss, data, &Arc::default(), 1)?;
        assert_eq!(
            a.to_scalar::<f32>()?.to_bits(),
            b.to_scalar::<f32>()?.to_bits()
        );
        let (ga, gb) = (a.backward()?, b.backward()?);
        assert!(
            gradient_bits(varmap, &ga)? == gradient_bits(varmap, &gb)?,
            "{threads} threads"
        );
    }
    Ok(())
}

/// A workspace reused across batches (as the learner reuses it across updates) gives exactly
/// what a fresh one gives: no value of an earlier, larger batch leaks into a later one.
#[test]
fn a_reused_workspace_gives_what_a_fresh_one_gives() -> Result<()> {
    let (varmap, net) = network(3, "actor", 13)?;
    let large = fused_batch(&sequences(3, &mut Rng::new(14)), 3)?;
    let mut short = sequences(3, &mut Rng::new(15));
    short.truncate(3);
    let small = fused_batch(&short, 3)?;
    let loss = Loss::Actor {
        n_actions: 3,
        clip: 0.2,
        ent_coef: 0.01,
    };
    // Small then large (the large batch's first rows overlap the small one's later steps),
    // then small again.
    reused_matches_fresh(
        &varmap,
        &net,
        loss,
        &[(&small, 1), (&large, 1), (&small, 1)],
    )
}

/// A batch refilled after a larger one runs exactly as a fresh one.
#[test]
fn a_refilled_batch_runs_as_a_fresh_one() -> Result<()> {
    let (_varmap, net) = network(3, "actor", 16)?;
    let (dims, params) = (net.dims(), net.flat_parameters()?.to_vec1::<f32>()?);
    let long: Vec<f32> = (0..7 * INPUT).map(|k| k as f32 * 0.01).collect();
    let short: Vec<f32> = (0..3 * INPUT).map(|k| 1.0 - k as f32 * 0.02).collect();
    let mut reused = Batch::new(INPUT, &[&long, &long, &short]).map_err(anyhow::Error::msg)?;
    reused
        .refill(INPUT, &[&short, &short])
        .map_err(anyhow::Error::msg)?;
    let fresh = Batch::new(INPUT, &[&short, &short]).map_err(anyhow::Error::msg)?;
    let (mut a, mut b) = (Tape::default(), Tape::default());
    kernel::forward(dims, &params, &reused, &mut a);
    kernel::forward(dims, &params, &fresh, &mut b);
    assert_eq!(a.out, b.out);
    Ok(())
}

/// Masked actions get a gradient of exactly 0, not a tiny denormal (which would make every
/// later pass through the network many times slower).
#[test]
fn masked_actions_get_exactly_zero_gradient() -> Result<()> {
    let (_varmap, net) = network(4, "actor", 17)?;
    let seqs = sequences(4, &mut Rng::new(18));
    let data = fused_batch(&seqs, 4)?;
    let chunk = only_chunk(&data);
    let params = net.flat_parameters()?.to_vec1::<f32>()?;
    let mut tape = Tape::default();
    kernel::forward(net.dims(), &params, &chunk.batch, &mut tape);
    let cells = chunk.batch.cells();
    kernel::actor_loss(&chunk.batch, 4, &chunk.targets, 0.2, 0.01, cells, &mut tape);
    let (b, mut masked) = (chunk.batch.b, 0);
    for t in 0..chunk.batch.t {
        for k in 0..chunk.batch.active[t] {
            let avail: Vec<f32> = (0..4)
                .map(|a| chunk.targets.avail[(t * 4 + a) * b + k])
                .collect();
            if avail.iter().all(|&m| m == 0.0) {
                continue; // the uniform fallback: every action has a gradient
            }
            for (a, &m) in avail.iter().enumerate() {
                let g = tape.dout[(t * 4 + a) * b + k];
                assert!(g.is_finite() && (g == 0.0 || g.is_normal()), "{g}");
                if m == 0.0 {
                    assert_eq!(g, 0.0, "step {t}, sequence {k}, action {a}");
                    masked += 1;
                }
            }
        }
    }
    assert!(masked > 5, "{masked} masked actions checked");
    Ok(())
}

#[test]
fn objective_refuses_mismatched_shapes() -> Result<()> {
    let (_varmap, net) = network(3, "actor", 9)?;
    let seqs = sequences(3, &mut Rng::new(1));
    let data = fused_batch(&seqs, 3)?;
    let work = Arc::new(Mutex::new(Workspace::default()));
    let wrong = Loss::Actor {
        n_actions: 4,
        clip: 0.2,
        ent_coef: 0.0,
    };
    let err = objective(&net.flat_parameters()?, net.dims(), wrong, &data, &work, 1).unwrap_err();
    assert!(err.to_string().contains("4 actions"), "{err}");
    let critic = Loss::Critic { clip: 0.2 };
    let err = objective(&net.flat_parameters()?, net.dims(), critic, &data, &work, 1).unwrap_err();
    assert!(err.to_string().contains("1 output"), "{err}");
    let short = Dims {
        input: INPUT,
        hidden: HIDDEN + 1,
        output: 3,
    };
    let ok = Loss::Actor {
        n_actions: 3,
        clip: 0.2,
        ent_coef: 0.0,
    };
    let err = objective(&net.flat_parameters()?, short, ok, &data, &work, 1).unwrap_err();
    assert!(err.to_string().contains("parameters given"), "{err}");
    Ok(())
}

#[test]
fn batches_refuse_ragged_or_unsorted_sequences() {
    let long = [0.0f32; 6];
    let short = [0.0f32; 3];
    let err = Batch::new(3, &[&short, &long]).unwrap_err();
    assert!(err.contains("longer than the one before"), "{err}");
    let err = Batch::new(4, &[&long]).unwrap_err();
    assert!(err.contains("not a multiple"), "{err}");
    let b = Batch::new(3, &[&long, &short, &short]).unwrap();
    assert_eq!(
        (b.b, b.t, b.active.clone(), b.cells()),
        (3, 2, vec![3, 1], 4)
    );
}

#[test]
fn fast_exp_is_accurate_over_the_whole_range() {
    let mut worst = 0.0f64;
    let mut x = -87.0f32;
    while x < 88.0 {
        let want = (x as f64).exp();
        let got = kernel::exp(x) as f64;
        worst = worst.max(((got - want) / want).abs());
        x += 0.0137;
    }
    assert!(worst < 3e-7, "relative error {worst}");
    assert_eq!(kernel::exp(0.0), 1.0);
    assert!(kernel::exp(-200.0) < 1e-37 && kernel::exp(-200.0) >= 0.0);
    assert!(kernel::exp(200.0) > 1e38 && kernel::exp(200.0).is_finite());
    assert!(kernel::exp(f32::NAN).is_nan());
}

/// The kernel's vectorisable exponential is isa-core's, bit for bit: on a dense sweep of
/// [-100, 100], the clamps' edges, the extremes, infinities and zeros.
#[test]
fn vectorised_exp_is_isa_cores_bit_for_bit() {
    let mut xs: Vec<f32> = (-2_000_000..=2_000_000).map(|k| k as f32 * 5e-5).collect();
    xs.extend([
        -87.0,
        88.0,
        -87.000_01,
        88.000_01,
        f32::MAX,
        f32::MIN,
        f32::MIN_POSITIVE,
        f32::INFINITY,
        f32::NEG_INFINITY,
        0.0,
        -0.0,
    ]);
    let mut rng = Rng::new(21);
    xs.extend((0..200_000).map(|_| f32::from_bits(rng.next_u32())));
    for x in xs {
        let (a, b) = (kernel::exp_vectorised(x), kernel::exp(x));
        assert!(
            a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
            "exp({x:e}): {a:e} vs {b:e}"
        );
    }
}

/// Gradients of every variable of `varmap` in `g`, in name order, as bits.
fn gradient_bits(varmap: &VarMap, g: &candle_core::backprop::GradStore) -> Result<Vec<u32>> {
    let data = varmap.data().lock().unwrap();
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut bits = Vec::new();
    for name in names {
        let grad = g.get(data[name].as_tensor()).expect("a gradient");
        bits.extend(
            grad.flatten_all()?
                .to_vec1::<f32>()?
                .iter()
                .map(|v| v.to_bits()),
        );
    }
    Ok(bits)
}

/// A batch of several chunks: the loss is still the mean over every cell of the batch (the
/// reference's), and its value and gradient are the same, bit for bit, on 1, 2, 3 or 5
/// threads.
#[test]
fn a_batch_of_several_chunks_matches_autograd_on_any_number_of_threads() -> Result<()> {
    let n_actions = 4;
    let (varmap, net) = network(n_actions, "actor", 21)?;
    let mut rng = Rng::new(22);
    // 3 full chunks and a short one, of ragged lengths.
    let lens: Vec<usize> = (0..3 * CHUNK_SEQUENCES + 5)
        .map(|_| 1 + rng.below(9) as usize)
        .collect();
    let seqs = sequences_of(&lens, n_actions, &mut rng);
    let data = fused_batch(&seqs, n_actions)?;
    assert_eq!(data.chunks().len(), 4);
    assert_eq!(data.sequences(), lens.len());
    assert_eq!(data.cells(), lens.iter().sum::<usize>());
    let (clip, ent_coef) = (0.2, 0.05);
    let (reference, g_ref, pl, ent) = reference_actor(&net, &seqs, n_actions, clip, ent_coef)?;
    let loss = Loss::Actor {
        n_actions,
        clip: clip as f32,
        ent_coef: ent_coef as f32,
    };
    let mut first: Option<(u32, Vec<u32>, kernel::ActorStats)> = None;
    for threads in [1, 2, 3, 5] {
        let work = Arc::new(Mutex::new(Workspace::default()));
        let fused = objective(
            &net.flat_parameters()?,
            net.dims(),
            loss,
            &data,
            &work,
            threads,
        )?;
        let g_fused = fused.backward()?;
        let stats = work.lock().unwrap().actor;
        let got = (
            fused.to_scalar::<f32>()?.to_bits(),
            gradient_bits(&varmap, &g_fused)?,
            stats,
        );
        match &first {
            None => {
                let (r, f) = (reference.to_scalar::<f32>()?, fused.to_scalar::<f32>()?);
                assert!((r - f).abs() < 1e-5, "loss {f}, reference {r}");
                let clipfrac = stats.clipfrac as f32;
                assert!((clipfrac - pl.clipfrac).abs() < 1e-6, "clipfrac {clipfrac}");
                assert!((stats.entropy as f32 - ent.to_scalar::<f32>()?).abs() < 1e-5);
                assert_same_gradients(&varmap, &g_ref, &g_fused)?;
                first = Some(got);
            }
            Some(want) => assert!(got == *want, "{threads} threads give other bits than 1"),
        }
    }
    // The critic's too.
    let (varmap, net) = network(1, "critic", 23)?;
    let mut first = None;
    for threads in [1, 2, 3, 5] {
        let work = Arc::new(Mutex::new(Workspace::default()));
        let l = Loss::Critic { clip: 0.2 };
        let fused = objective(
            &net.flat_parameters()?,
            net.dims(),
            l,
            &data,
            &work,
            threads,
        )?;
        let got = (
            fused.to_scalar::<f32>()?.to_bits(),
            gradient_bits(&varmap, &fused.backward()?)?,
        );
        match &first {
            None => first = Some(got),
            Some(want) => assert!(
                got == *want,
                "critic: {threads} threads give other bits than 1"
            ),
        }
    }
    Ok(())
}

/// The partition into chunks: consecutive runs of `CHUNK_SEQUENCES` sequences in the order
/// given, each cell's targets in its sequence's chunk, and a bad cell refused.
#[test]
fn an_update_batch_cuts_its_sequences_into_consecutive_chunks() -> Result<()> {
    let mut rng = Rng::new(24);
    let lens: Vec<usize> = (0..CHUNK_SEQUENCES + 3).map(|k| 40 - k).collect();
    let seqs = sequences_of(&lens, 3, &mut rng);
    let data = fused_batch(&seqs, 3)?;
    let sizes: Vec<usize> = data.chunks().iter().map(|c| c.batch.b).collect();
    assert_eq!(sizes, [CHUNK_SEQUENCES, 3]);
    // Sequence CHUNK_SEQUENCES + 1 (length 40 - 33 = 7) is the second chunk's second.
    let second = &data.chunks()[1];
    assert_eq!(second.batch.t, 40 - CHUNK_SEQUENCES);
    let k = CHUNK_SEQUENCES + 1;
    let c = second.batch.cell(2, 1);
    assert_eq!(second.targets.actions[c], seqs[k].actions[2]);
    assert_eq!(second.targets.advantages[c], seqs[k].adv[2]);
    let mut data = Arc::try_unwrap(data).unwrap();
    let avail = [1.0f32; 3];
    let cell = CellTargets {
        action: 0,
        avail: &avail,
        old_log_prob: 0.0,
        advantage: 0.0,
        old_value: 0.0,
        ret: 0.0,
    };
    let err = data.set(k, 7, cell).unwrap_err();
    assert!(err.contains("no step 7"), "{err}");
    let err = data.set(lens.len(), 0, cell).unwrap_err();
    assert!(err.contains("no sequence 35"), "{err}");
    let two = CellTargets {
        avail: &avail[..2],
        ..cell
    };
    let err = data.set(0, 0, two).unwrap_err();
    assert!(err.contains("2 availabilities"), "{err}");
    let err = data
        .set(0, 0, CellTargets { action: 3, ..cell })
        .unwrap_err();
    assert!(err.contains("action 3"), "{err}");
    // A refused refill leaves no chunk of the batch before it.
    let long: Vec<f32> = vec![0.0; 2 * INPUT];
    let err = data
        .refill(INPUT, 3, CHUNK_SEQUENCES, &[&long[..INPUT], &long], None)
        .unwrap_err();
    assert!(err.contains("longer than the one before"), "{err}");
    assert!(data.chunks().is_empty() && data.cells() == 0);
    let err = data.refill(INPUT, 3, 0, &[&long], None).unwrap_err();
    assert!(err.contains("at least 1 sequence"), "{err}");
    Ok(())
}

/// A centralised critic's inputs (MAPPO's V(s)) go into the same chunks as the actor's, the
/// critic's loss reads them (the actor's does not), and inputs that do not match the
/// sequences are refused.
#[test]
fn a_centralised_critic_reads_its_own_chunked_inputs() -> Result<()> {
    let mut rng = Rng::new(31);
    let lens: Vec<usize> = (0..CHUNK_SEQUENCES + 3).map(|k| 40 - k).collect();
    let seqs = sequences_of(&lens, 3, &mut rng);
    let width = 5;
    let critic: Vec<Vec<f32>> = lens
        .iter()
        .map(|&l| (0..l * width).map(|_| rng.next_f32()).collect())
        .collect();
    let inputs: Vec<&[f32]> = seqs.iter().map(|s| s.inputs.as_slice()).collect();
    let critic_inputs: Vec<&[f32]> = critic.iter().map(Vec::as_slice).collect();
    let mut data = UpdateBatch::empty(INPUT);
    let with = Some((width, critic_inputs.as_slice()));
    data.refill(INPUT, 3, CHUNK_SEQUENCES, &inputs, with)
        .map_err(anyhow::Error::msg)?;
    let critic_loss = Loss::Critic { clip: 0.2 };
    assert_eq!(data.input_of(critic_loss), width);
    let second = &data.chunks()[1];
    let own = second.inputs(critic_loss);
    assert_eq!((own.b, own.t, own.input), (3, 40 - CHUNK_SEQUENCES, width));
    let actor_loss = Loss::Actor {
        n_actions: 3,
        clip: 0.2,
        ent_coef: 0.0,
    };
    assert_eq!(second.inputs(actor_loss).input, INPUT);
    // A critic of the actor's input width does not fit the batch's critic inputs.
    let (_varmap, net) = network(1, "critic", 32)?;
    let work = Arc::new(Mutex::new(Workspace::default()));
    let data = Arc::new(data);
    let err = objective(
        &net.flat_parameters()?,
        net.dims(),
        critic_loss,
        &data,
        &work,
        1,
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains(&format!("the batch has {width} input features")),
        "{err}"
    );
    let mut data = Arc::try_unwrap(data).unwrap();
    // The same batch without critic inputs: the critic reads the actor's.
    let mut plain = data.clone();
    plain
        .refill(INPUT, 3, CHUNK_SEQUENCES, &inputs, None)
        .map_err(anyhow::Error::msg)?;
    assert_eq!(plain.input_of(critic_loss), INPUT);
    assert!(plain.chunks().iter().all(|c| c.critic_batch.is_none()));
    // Critic inputs of one step too few, or one sequence short, are refused.
    let short: Vec<&[f32]> = critic_inputs
        .iter()
        .enumerate()
        .map(|(k, c)| if k == 4 { &c[width..] } else { *c })
        .collect();
    let err = data
        .refill(INPUT, 3, CHUNK_SEQUENCES, &inputs, Some((width, &short)))
        .unwrap_err();
    assert!(
        err.contains("sequence 4 has 36 steps, its critic inputs 35"),
        "{err}"
    );
    let err = data
        .refill(
            INPUT,
            3,
            CHUNK_SEQUENCES,
            &inputs,
            Some((width, &critic_inputs[1..])),
        )
        .unwrap_err();
    assert!(
        err.contains("34 sequences of critic inputs for 35"),
        "{err}"
    );
    assert!(data.chunks().is_empty());
    Ok(())
}

/// One workspace reused across batches of 4, 2 and 4 chunks on changing thread counts gives
/// what a fresh one on one thread gives, bit for bit.
#[test]
fn a_reused_workspace_across_chunk_counts_and_threads_gives_the_same_bits() -> Result<()> {
    let (varmap, net) = network(3, "actor", 26)?;
    let mut rng = Rng::new(27);
    let mut batch = |n: usize| -> Result<Arc<UpdateBatch>> {
        let lens: Vec<usize> = (0..n).map(|_| 1 + rng.below(8) as usize).collect();
        fused_batch(&sequences_of(&lens, 3, &mut rng), 3)
    };
    let (four, two) = (batch(3 * CHUNK_SEQUENCES + 1)?, batch(2 * CHUNK_SEQUENCES)?);
    let loss = Loss::Actor {
        n_actions: 3,
        clip: 0.2,
        ent_coef: 0.01,
    };
    let runs = [(&four, 3), (&two, 1), (&four, 2), (&two, 4)];
    reused_matches_fresh(&varmap, &net, loss, &runs)
}

/// The heavier lane's cells under a dealing.
fn heaviest(cells: &[usize], lanes: &[usize], threads: usize) -> usize {
    let mut load = vec![0; threads];
    for (c, &l) in cells.iter().zip(lanes) {
        assert!(l < threads, "lane {l} of {threads}");
        load[l] += c;
    }
    load.into_iter().max().unwrap_or(0)
}

/// The schedule's model: chunks by decreasing cells, each to the lane free first (longest
/// processing time first), within Graham's 4/3 of the best split (checked against every split
/// of small random batches on two and three lanes).
#[test]
fn chunks_are_dealt_out_by_their_cells() {
    use host_trainer::fused::deal;
    // A 3m batch's chunks: 1896, then 1184 + 697 + 550 on the other lane, then 506 and 480
    // back on the first.
    let cells = [1896, 1184, 697, 550, 506, 480];
    assert_eq!(deal(&cells, 2), [0, 1, 1, 1, 0, 0]);
    assert_eq!(heaviest(&cells, &deal(&cells, 2), 2), 2882);
    let mut rng = Rng::new(25);
    for _ in 0..200 {
        let k = 1 + rng.below(8) as usize;
        let cells: Vec<usize> = (0..k).map(|_| rng.below(3000) as usize).collect();
        for threads in [2usize, 3] {
            let splits = threads.pow(k as u32);
            let best = (0..splits)
                .map(|mut code| {
                    let lanes: Vec<usize> = (0..k)
                        .map(|_| {
                            let l = code % threads;
                            code /= threads;
                            l
                        })
                        .collect();
                    heaviest(&cells, &lanes, threads)
                })
                .min()
                .unwrap();
            let got = heaviest(&cells, &deal(&cells, threads), threads);
            assert!(
                3 * got <= 4 * best,
                "{cells:?} on {threads}: {got} against {best}"
            );
        }
    }
    let cells = [900, 100, 500, 500, 300];
    let lanes = deal(&cells, 3);
    assert_eq!(lanes, [0, 2, 1, 2, 1]);
    assert_eq!(heaviest(&cells, &lanes, 3), 900);
    // More threads than chunks: one chunk each; one thread: all on it.
    assert_eq!(deal(&[5, 9], 4), [1, 0]);
    assert_eq!(deal(&[5, 9, 1], 1), [0, 0, 0]);
    assert!(deal(&[], 2).is_empty());
}
