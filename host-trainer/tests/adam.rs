//! Our Adam against candle-nn's `AdamW`: the same parameters, fed the same gradients, stay
//! equal bit for bit, step after step, with the trainer's settings and with weight decay.

use anyhow::Result;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{AdamW, Init, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use host_trainer::adam::Adam;
use isa_core::rng::Rng;

/// Two parameters (a matrix and a vector) registered in a fresh map, drawn from `seed`.
fn params(seed: u64) -> Result<(VarMap, Vec<Tensor>)> {
    let vars = VarMap::new();
    let vb = VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu);
    let w = vb.get_with_hints((4, 3), "net.w", Init::Const(0.0))?;
    let b = vb.get_with_hints(4, "net.b", Init::Const(0.0))?;
    let mut rng = Rng::new(seed);
    let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.next_f32() * 2.0 - 1.0).collect() };
    let mut vars = vars;
    vars.set_one("net.w", Tensor::from_vec(draw(12), (4, 3), &Device::Cpu)?)?;
    vars.set_one("net.b", Tensor::from_vec(draw(4), 4, &Device::Cpu)?)?;
    Ok((vars, vec![w, b]))
}

/// A loss whose gradients depend on the parameters and on the step (so that the moments see
/// varied, signed gradients of different sizes): `sum(tanh(w x + b) * c) + 0.1 |w|^2`.
fn loss(p: &[Tensor], step: usize) -> Result<Tensor> {
    let mut rng = Rng::with_stream(step as u64, 7);
    let mut draw = |n: usize, s: f32| -> Vec<f32> {
        (0..n).map(|_| (rng.next_f32() * 2.0 - 1.0) * s).collect()
    };
    let x = Tensor::from_vec(draw(3 * 5, 3.0), (3, 5), &Device::Cpu)?;
    let c = Tensor::from_vec(draw(4 * 5, 10.0), (4, 5), &Device::Cpu)?;
    let y = p[0]
        .matmul(&x)?
        .broadcast_add(&p[1].unsqueeze(1)?)?
        .tanh()?;
    Ok(((y * c)?.sum_all()? + (p[0].sqr()?.sum_all()? * 0.1)?)?)
}

fn values(p: &[Tensor]) -> Result<Vec<u32>> {
    let mut out = Vec::new();
    for t in p {
        out.extend(
            t.flatten_all()?
                .to_vec1::<f32>()?
                .iter()
                .map(|v| v.to_bits()),
        );
    }
    Ok(out)
}

fn check(params_adam: ParamsAdamW, steps: usize) -> Result<()> {
    let (vars_a, pa) = params(3)?;
    let (vars_b, pb) = params(3)?;
    let mut candle = AdamW::new(vars_a.all_vars(), params_adam.clone())?;
    let mut ours = Adam::new(&vars_b, params_adam)?;
    assert_eq!(values(&pa)?, values(&pb)?);
    let start = values(&pa)?;
    for step in 0..steps {
        candle.step(&loss(&pa, step)?.backward()?)?;
        ours.step(&loss(&pb, step)?.backward()?)?;
        assert_eq!(values(&pa)?, values(&pb)?, "step {step}");
    }
    assert_ne!(values(&pa)?, start, "the parameters moved");
    assert_eq!(ours.step_count(), steps);
    Ok(())
}

#[test]
fn equals_candle_adamw_with_the_trainers_settings() -> Result<()> {
    // As `Learner::new` builds it.
    check(
        ParamsAdamW {
            lr: 5e-4,
            eps: 1e-5,
            weight_decay: 0.0,
            ..ParamsAdamW::default()
        },
        200,
    )
}

#[test]
fn equals_candle_adamw_with_weight_decay_and_a_large_rate() -> Result<()> {
    check(
        ParamsAdamW {
            lr: 0.05,
            ..ParamsAdamW::default()
        },
        100,
    )
}

#[test]
fn a_parameter_without_gradient_is_left_alone() -> Result<()> {
    let (vars, p) = params(5)?;
    let mut opt = Adam::new(
        &vars,
        ParamsAdamW {
            lr: 0.1,
            weight_decay: 0.0,
            ..Default::default()
        },
    )?;
    let before_b = p[1].to_vec1::<f32>()?;
    // Only `w` takes part in this loss.
    opt.step(&p[0].sqr()?.sum_all()?.backward()?)?;
    assert_eq!(p[1].to_vec1::<f32>()?, before_b);
    let (_, _, v_b) = opt.moments().find(|(n, _, _)| *n == "net.b").unwrap();
    assert!(v_b.iter().all(|&v| v == 0.0));
    Ok(())
}

#[test]
fn restored_state_continues_the_same_steps() -> Result<()> {
    let settings = ParamsAdamW {
        lr: 0.01,
        weight_decay: 0.0,
        ..Default::default()
    };
    let (vars_a, pa) = params(9)?;
    let mut a = Adam::new(&vars_a, settings.clone())?;
    for step in 0..10 {
        a.step(&loss(&pa, step)?.backward()?)?;
    }
    // A second optimiser over a copy of the parameters, given the first one's state.
    let (mut vars_b, pb) = params(0)?;
    for (name, t) in [("net.w", &pa[0]), ("net.b", &pa[1])] {
        vars_b.set_one(name, t.copy()?)?;
    }
    let mut b = Adam::new(&vars_b, settings)?;
    let saved: Vec<(String, Vec<f32>, Vec<f32>)> = a
        .moments()
        .map(|(n, m, v)| (n.to_string(), m.to_vec(), v.to_vec()))
        .collect();
    b.set_state(a.step_count(), |name| {
        let (_, m, v) = saved.iter().find(|(n, _, _)| n == name).unwrap();
        Ok((m.clone(), v.clone()))
    })?;
    for step in 10..20 {
        a.step(&loss(&pa, step)?.backward()?)?;
        b.step(&loss(&pb, step)?.backward()?)?;
    }
    assert_eq!(values(&pa)?, values(&pb)?);
    // A moment of the wrong length is refused, naming the parameter.
    let err = b
        .set_state(1, |_| Ok((vec![0.0; 2], vec![0.0; 2])))
        .unwrap_err();
    assert!(format!("{err:#}").contains("net.b"), "{err:#}");
    let _: &[Var] = b.vars();
    Ok(())
}
