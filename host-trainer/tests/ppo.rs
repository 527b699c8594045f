//! PPO maths against worked values. The expected numbers come from this NumPy program:
//!
//! ```python
//! import numpy as np
//! def gae(r, v, boot, g, l):
//!     T = len(r); adv = np.zeros(T); last = 0; nv = boot
//!     for t in reversed(range(T)):
//!         d = r[t] + g * nv - v[t]; last = d + g * l * last; adv[t] = last; nv = v[t]
//!     return adv, adv + np.array(v)
//! gae([0, 0, 1], [0.5, 0.4, 0.9], 0.0, 0.9, 0.95)  # [0.2836525 0.4955 0.1], [0.7836525 0.8955 1.]
//! gae([0, 0, 1], [0.5, 0.4, 0.9], 0.7, 0.9, 0.95)  # [0.74419825 1.03415 0.73], [1.24419825 1.43415 1.63]
//! logits = np.array([[1.0, 2.0, 0.5], [0.1, -0.3, 0.2]]); avail = np.array([[1, 1, 0], [1, 1, 1.]])
//! m = logits + (avail - 1) * 1e10
//! lp = m - np.log(np.exp(m - m.max(1, keepdims=True)).sum(1, keepdims=True)) - m.max(1, keepdims=True)
//! # lp[0, :2] = [-1.313261688 -0.313261688], lp[1] = [-1.020827656 -1.420827656 -0.920827656]
//! p = np.exp(lp); -(p * lp * avail).sum(1)  # [0.582203109 1.077614339]
//! new = np.array([-0.5, -1.0, -0.2, -2.0]); old = np.array([-0.7, -0.9, -0.2, -1.0])
//! adv = np.array([1.0, -2.0, 0.5, 3.0]); valid = np.array([1, 1, 1, 0.])
//! ratio = np.exp(new - old); s1 = ratio * adv; s2 = np.clip(ratio, 0.8, 1.2) * adv
//! -(np.minimum(s1, s2) * valid).sum() / valid.sum()            # 0.03655827869063977
//! ((np.abs(ratio - 1) > 0.2) * valid).sum() / valid.sum()      # 0.3333333333333333
//! (((ratio - 1) - (new - old)) * valid).sum() / valid.sum()    # 0.008746725398709835
//! v = np.array([0.5, 1.5, -0.2, 3.0]); vo = np.array([0.4, 1.0, 0.0, 0.0]); R = np.array([1.0, 1.0, 0.1, 0.0])
//! vc = vo + np.clip(v - vo, -0.2, 0.2)
//! 0.5 * (np.maximum((v - R)**2, (vc - R)**2) * valid).sum() / valid.sum()  # 0.09833333333333334
//! beta = 0.9; rm = rs = db = 0.0
//! for b in [[1, 2, 3], [4, 5]]:
//!     b = np.array(b, float); rm = rm*beta + b.mean()*(1-beta); rs = rs*beta + (b**2).mean()*(1-beta); db = db*beta + (1-beta)
//! mean = rm / db; var = max(rs / db - mean**2, 1e-2)  # 3.315789473684211, 2.005540166204982
//! (3.0 - mean) / np.sqrt(var)                          # -0.2229882438741505
//! a = np.array([1., 2., 3.]); (a - a.mean()) / (a.std() + 1e-5)  # [-1.224729872 0. 1.224729872]
//! ```

// The expected values are NumPy's, copied digit for digit.
#![allow(clippy::excessive_precision)]

use anyhow::Result;
use candle_core::{Device, Tensor};
use host_trainer::ppo::{gae, normalize_advantages, Sequence, ValueNorm};

mod reference;
use reference::{entropy, log_prob_of, masked_log_softmax, policy_loss, value_loss};

fn close(a: &[f32], b: &[f64], tol: f32) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert!((x - *y as f32).abs() <= tol, "{a:?} vs {b:?}");
    }
}

#[test]
fn gae_terminal_and_timeout() -> Result<()> {
    let (mut adv, mut ret) = ([0.0; 3], [0.0; 3]);
    gae(
        &[0.0, 0.0, 1.0],
        &[0.5, 0.4, 0.9],
        0.0,
        0.9,
        0.95,
        &mut adv,
        &mut ret,
    )?;
    close(&adv, &[0.2836525, 0.4955, 0.1], 1e-6);
    close(&ret, &[0.7836525, 0.8955, 1.0], 1e-6);
    gae(
        &[0.0, 0.0, 1.0],
        &[0.5, 0.4, 0.9],
        0.7,
        0.9,
        0.95,
        &mut adv,
        &mut ret,
    )?;
    close(&adv, &[0.74419825, 1.03415, 0.73], 1e-6);
    close(&ret, &[1.24419825, 1.43415, 1.63], 1e-6);
    assert!(gae(&[0.0; 3], &[0.0; 2], 0.0, 0.9, 0.95, &mut adv, &mut ret).is_err());
    Ok(())
}

#[test]
fn advantages_normalised_over_valid_steps() -> Result<()> {
    let mut a = [1.0, 2.0, 100.0, 3.0];
    normalize_advantages(&mut a, &[true, true, false, true])?;
    close(&a, &[-1.224729872, 0.0, 0.0, 1.224729872], 1e-5);
    let mut none = [5.0, 6.0];
    normalize_advantages(&mut none, &[false, false])?;
    assert_eq!(none, [0.0, 0.0]);
    Ok(())
}

#[test]
fn value_norm_running_statistics() {
    let mut vn = ValueNorm::new(0.9);
    vn.update(&[1.0, 2.0, 3.0]);
    vn.update(&[4.0, 5.0]);
    let (mean, var) = vn.mean_var();
    assert!((mean - 3.315789473684211).abs() < 1e-12);
    assert!((var - 2.005540166204982).abs() < 1e-12);
    assert!((vn.normalize(3.0) + 0.2229882438741505).abs() < 1e-6);
    assert!((vn.denormalize(vn.normalize(7.5)) - 7.5).abs() < 1e-5);
    let restored = ValueNorm::from_parts(0.9, vn.to_parts());
    assert_eq!(restored, vn);
    // Before any update the variance floor keeps normalisation finite.
    assert!(ValueNorm::default().normalize(1.0).is_finite());
}

#[test]
fn masked_categorical() -> Result<()> {
    let dev = Device::Cpu;
    let logits = Tensor::new(&[[1.0f32, 2.0, 0.5], [0.1, -0.3, 0.2]], &dev)?;
    let avail = Tensor::new(&[[1.0f32, 1.0, 0.0], [1.0, 1.0, 1.0]], &dev)?;
    let lp = masked_log_softmax(&logits, &avail)?;
    let rows = lp.to_vec2::<f32>()?;
    close(&rows[0][..2], &[-1.313261688, -0.313261688], 1e-6);
    assert!(rows[0][2] < -1e9, "the unavailable action has no mass");
    close(&rows[1], &[-1.020827656, -1.420827656, -0.920827656], 1e-6);
    let actions = Tensor::new(&[1u32, 2], &dev)?;
    close(
        &log_prob_of(&lp, &actions)?.to_vec1::<f32>()?,
        &[-0.3132616875182228, -0.9208276555532593],
        1e-6,
    );
    close(
        &entropy(&lp, &avail)?.to_vec1::<f32>()?,
        &[0.582203109, 1.077614339],
        1e-6,
    );
    Ok(())
}

#[test]
fn clipped_losses() -> Result<()> {
    let dev = Device::Cpu;
    let t = |v: &[f32]| Tensor::new(v, &dev);
    let valid = t(&[1.0, 1.0, 1.0, 0.0])?;
    let pl = policy_loss(
        &t(&[-0.5, -1.0, -0.2, -2.0])?,
        &t(&[-0.7, -0.9, -0.2, -1.0])?,
        &t(&[1.0, -2.0, 0.5, 3.0])?,
        &valid,
        0.2,
    )?;
    close(&[pl.loss.to_scalar::<f32>()?], &[0.03655827869063977], 1e-6);
    close(&[pl.clipfrac], &[1.0 / 3.0], 1e-6);
    close(&[pl.approx_kl], &[0.008746725398709835], 1e-6);
    let vl = value_loss(
        &t(&[0.5, 1.5, -0.2, 3.0])?,
        &t(&[0.4, 1.0, 0.0, 0.0])?,
        &t(&[1.0, 1.0, 0.1, 0.0])?,
        &valid,
        0.2,
    )?;
    close(&[vl.to_scalar::<f32>()?], &[0.09833333333333334], 1e-6);
    Ok(())
}

fn sequence(reward: f32) -> host_trainer::ppo::Sequence {
    host_trainer::ppo::Sequence {
        inputs: vec![0.5; 3 * 4],
        critic_inputs: Vec::new(),
        actions: vec![0, 1, 2],
        avail: vec![1.0; 3 * 3],
        log_probs: vec![-(3.0f32).ln(); 3],
        values: vec![0.0; 3],
        rewards: vec![0.0, reward, 1.0],
        bootstrap: 0.0,
        terminal: true,
    }
}

fn params() -> host_trainer::ppo::PpoParams {
    host_trainer::ppo::PpoParams {
        gamma: 0.9,
        gae_lambda: 0.95,
        clip_coef: 0.2,
        vf_coef: 0.5,
        ent_coef: 0.001,
        max_grad_norm: 10.0,
        update_epochs: 2,
        chunk: 32,
        threads: 1,
    }
}

#[test]
fn an_update_moves_the_policy_towards_the_advantage() -> Result<()> {
    use host_trainer::ppo::Learner;
    let mut rng = isa_core::rng::Rng::new(0);
    let mut learner = Learner::new(4, 8, 3, 1e-2, 1e-5, &mut rng)?;
    // Action 2 at the last step is paid 1, the others nothing: its probability must grow.
    let x = Tensor::new(&[[[0.5f32; 4]; 3]], learner.device())?;
    let before = learner.actor.unroll_stepwise(&x)?.to_vec3::<f32>()?;
    let stats = learner.update(&[sequence(0.0), sequence(0.0)], &params())?;
    assert!(stats.entropy > 0.0 && stats.value_loss.is_finite());
    let after = learner.actor.unroll_stepwise(&x)?.to_vec3::<f32>()?;
    let margin = |l: &Vec<f32>| l[2] - l[0].max(l[1]);
    assert!(margin(&after[0][2]) > margin(&before[0][2]));
    Ok(())
}

#[test]
fn a_nan_in_the_loss_stops_the_update() -> Result<()> {
    use host_trainer::ppo::Learner;
    let mut learner = Learner::new(4, 8, 3, 1e-3, 1e-5, &mut isa_core::rng::Rng::new(0))?;
    let err = learner
        .update(&[sequence(f32::NAN)], &params())
        .unwrap_err()
        .to_string();
    assert!(err.contains("NaN") && err.contains("stopping"), "{err}");
    Ok(())
}

/// 80 sequences of ragged lengths (three chunks of 32) of 4 inputs and 3 actions; with
/// `critic` inputs of that many features each (a centralised critic's).
fn ragged_sequences(
    critic: usize,
    rng: &mut isa_core::rng::Rng,
) -> Vec<host_trainer::ppo::Sequence> {
    (0..80)
        .map(|k| {
            let len = 1 + (k * 7) % 11;
            host_trainer::ppo::Sequence {
                inputs: (0..len * 4).map(|_| rng.next_f32() - 0.5).collect(),
                critic_inputs: (0..len * critic).map(|_| rng.next_f32() - 0.5).collect(),
                actions: (0..len).map(|_| rng.below(3)).collect(),
                avail: vec![1.0; len * 3],
                log_probs: vec![-(3.0f32).ln(); len],
                values: (0..len).map(|_| rng.next_f32()).collect(),
                rewards: (0..len)
                    .map(|_| (rng.next_f32() < 0.2) as u8 as f32)
                    .collect(),
                bootstrap: 0.5,
                terminal: k % 3 == 0,
            }
        })
        .collect()
}

/// A learner of 4 inputs, hidden 8 and 3 actions, seed 0; its critic centralised on `critic`
/// inputs of its own (0: the actor's).
fn learner(critic: usize) -> Result<host_trainer::ppo::Learner> {
    use host_trainer::ppo::Learner;
    let rng = &mut isa_core::rng::Rng::new(0);
    let central = (critic > 0).then_some(critic);
    Ok(Learner::with_critic(4, central, 8, 3, 1e-2, 1e-5, rng)?)
}

/// Every parameter's bits, actor then critic, in name order.
fn parameter_bits(learner: &host_trainer::ppo::Learner) -> Result<Vec<u32>> {
    let mut bits = Vec::new();
    for vars in [&learner.actor_vars, &learner.critic_vars] {
        let data = vars.data().lock().unwrap();
        let mut names: Vec<&String> = data.keys().collect();
        names.sort();
        for name in names {
            let v = data[name].as_tensor().flatten_all()?.to_vec1::<f32>()?;
            bits.extend(v.iter().map(|x| x.to_bits()));
        }
    }
    Ok(bits)
}

/// Updates on 1, 2 and 3 threads leave the same weights, optimiser state and statistics, bit
/// for bit, on a batch of several chunks; with a critic on inputs of `critic` features of its
/// own (0: the actor's).
fn same_bits_on_any_number_of_threads(critic: usize) -> Result<()> {
    let seqs = ragged_sequences(critic, &mut isa_core::rng::Rng::new(3));
    let mut outcomes = Vec::new();
    for threads in [1, 2, 3] {
        let mut learner = learner(critic)?;
        let p = host_trainer::ppo::PpoParams {
            threads,
            ..params()
        };
        let mut stats = Vec::new();
        for _ in 0..2 {
            stats.push(learner.update(&seqs, &p)?.to_bits());
        }
        outcomes.push((threads, stats, parameter_bits(&learner)?));
    }
    let (_, stats, bits) = &outcomes[0];
    for (threads, s, b) in &outcomes[1..] {
        assert_eq!(s, stats, "{threads} threads: other statistics than 1");
        assert!(b == bits, "{threads} threads: other weights than 1");
    }
    Ok(())
}

#[test]
fn an_update_gives_the_same_bits_on_any_number_of_threads() -> Result<()> {
    same_bits_on_any_number_of_threads(0)
}

#[test]
fn a_centralised_critics_update_gives_the_same_bits_on_any_number_of_threads() -> Result<()> {
    same_bits_on_any_number_of_threads(6)
}

/// The non-empty sequences of `s`, longest first (stable), as an update orders them.
fn longest_first(s: &[Sequence]) -> Vec<Sequence> {
    let mut v: Vec<Sequence> = s.iter().filter(|s| !s.is_empty()).cloned().collect();
    v.sort_by_key(|s| std::cmp::Reverse(s.len()));
    v
}

/// An update's GAE takes its values from the critic it starts from, not from the values
/// stored when the sequences were played: after a first update has moved the critic, the
/// second's report gives, per sequence, the first value of [`Learner::values_now`] (bit for
/// bit) and the stored one beside it.
#[test]
fn gae_takes_the_values_of_the_critic_of_the_update() -> Result<()> {
    let seqs = ragged_sequences(0, &mut isa_core::rng::Rng::new(3));
    let mut l = learner(0)?;
    l.update(&seqs, &params())?;
    let order = longest_first(&seqs);
    let now = l.values_now(&order.iter().collect::<Vec<_>>())?;
    assert_eq!(
        now.iter().map(Vec::len).collect::<Vec<_>>(),
        order.iter().map(Sequence::len).collect::<Vec<_>>()
    );
    l.update(&seqs, &params())?;
    let report = &l.last_report().sequences;
    assert_eq!(report.len(), seqs.len());
    let mut differ = 0;
    // The report is in the sequences' order, `now` longest first (a stable sort).
    let mut by_len: Vec<usize> = (0..seqs.len()).filter(|&k| !seqs[k].is_empty()).collect();
    by_len.sort_by_key(|&k| std::cmp::Reverse(seqs[k].len()));
    for (&k, now) in by_len.iter().zip(&now) {
        let r = &report[k];
        assert_eq!(r.value_first.to_bits(), now[0].to_bits(), "sequence {k}");
        assert_eq!(r.value_first_acting.to_bits(), seqs[k].values[0].to_bits());
        differ += usize::from(r.value_first != r.value_first_acting);
    }
    assert!(differ > 0, "the stored values are the critic's");
    Ok(())
}

/// A centralised critic (MAPPO's) reads each sequence's `critic_inputs` and the actor its
/// `inputs`: the critic's values ([`Learner::values_now`], which the advantages come from)
/// change with the critic inputs and not with the actor's; in a one-epoch update (its
/// figures those of the weights before the step) other critic inputs change the value loss
/// and, through the advantages, the policy loss, but not the policy's entropy; sequences
/// whose critic inputs do not fit the critic are refused.
#[test]
fn a_centralised_critic_reads_its_own_inputs_and_the_actor_its_own() -> Result<()> {
    let seqs = ragged_sequences(6, &mut isa_core::rng::Rng::new(3));
    let (mut other, mut other_actor) = (seqs.clone(), seqs.clone());
    let mut rng = isa_core::rng::Rng::new(11);
    for s in &mut other {
        s.critic_inputs.iter_mut().for_each(|x| *x = rng.next_f32());
    }
    for s in &mut other_actor {
        s.inputs.iter_mut().for_each(|x| *x = rng.next_f32());
    }
    let (mut a, mut b) = (learner(6)?, learner(6)?);
    assert_eq!(a.critic_input(), Some(6));
    assert_eq!(learner(0)?.critic_input(), None);
    let values = |s: &[Sequence]| -> Result<Vec<Vec<f32>>> {
        let order = longest_first(s);
        Ok(a.values_now(&order.iter().collect::<Vec<_>>())?)
    };
    let here = values(&seqs)?;
    assert!(here != values(&other)?, "the critic reads its own inputs");
    assert!(here == values(&other_actor)?, "and not the actor's");
    let one = host_trainer::ppo::PpoParams {
        update_epochs: 1,
        ..params()
    };
    let (sa, sb) = (a.update(&seqs, &one)?, b.update(&other, &one)?);
    assert_eq!(sa.entropy.to_bits(), sb.entropy.to_bits());
    assert_ne!(sa.value_loss, sb.value_loss);
    assert_ne!(sa.policy_loss, sb.policy_loss);
    assert!(parameter_bits(&a)? != parameter_bits(&b)?);
    // Critic inputs missing, or of the actor's width, are refused.
    let mut wrong = seqs.clone();
    wrong[5].critic_inputs.clear();
    let err = a.update(&wrong, &params()).unwrap_err().to_string();
    assert!(err.contains("sequence 5 has inconsistent lengths"), "{err}");
    let err = learner(0)?
        .update(&seqs, &params())
        .unwrap_err()
        .to_string();
    assert!(err.contains("inconsistent lengths"), "{err}");
    Ok(())
}

#[test]
fn a_warm_started_actor_acts_as_the_one_it_came_from_whatever_the_goal() -> Result<()> {
    use candle_core::Device;
    use host_trainer::ppo::Learner;
    let mut rng = isa_core::rng::Rng::new(5);
    // An exploration learner of 4 inputs, then a goal-conditioned one of 4 + 3 (goal last).
    let mut explore = Learner::new(4, 8, 3, 1e-2, 1e-5, &mut rng)?;
    // Train the first a little, so that its weights are not an initialisation's.
    explore.update(&[sequence(1.0), sequence(0.0)], &params())?;
    let mut goal = Learner::new(7, 8, 3, 1e-2, 1e-5, &mut rng)?;
    let critic_before = goal
        .critic
        .parameters()
        .map(|t| t.flatten_all().unwrap().to_vec1::<f32>().unwrap());
    goal.warm_start_actor(&explore)?;
    let dev = Device::Cpu;
    let x = Tensor::new(&[[0.5f32, -1.0, 2.0, 0.25]], &dev)?;
    let h = Tensor::new(&[[0.1f32, -0.2, 0.3, 0.0, 0.5, -0.5, 0.2, 0.7]], &dev)?;
    let (want, want_h) = explore.actor.step(&x, &h)?;
    for g in [[0.0f32, 0.0, 0.0], [3.0, -7.0, 11.0]] {
        let xg = Tensor::cat(&[&x, &Tensor::new(&[g], &dev)?], 1)?;
        let (got, got_h) = goal.actor.step(&xg, &h)?;
        assert_eq!(got.to_vec2::<f32>()?, want.to_vec2::<f32>()?, "goal {g:?}");
        assert_eq!(got_h.to_vec2::<f32>()?, want_h.to_vec2::<f32>()?);
    }
    // The critic is untouched.
    let critic_after = goal
        .critic
        .parameters()
        .map(|t| t.flatten_all().unwrap().to_vec1::<f32>().unwrap());
    assert_eq!(critic_before, critic_after);
    // Another hidden size, or fewer inputs, does not fit.
    let mut other = Learner::new(7, 6, 3, 1e-2, 1e-5, &mut rng)?;
    assert!(other
        .warm_start_actor(&explore)
        .unwrap_err()
        .to_string()
        .contains("does not fit"));
    let mut narrow = Learner::new(3, 8, 3, 1e-2, 1e-5, &mut rng)?;
    assert!(narrow
        .warm_start_actor(&explore)
        .unwrap_err()
        .to_string()
        .contains("does not fit"));
    Ok(())
}
