//! The recurrent network: orthogonal initialisation statistics, parameter names, the
//! LayerNorm on the head path only. (The fused objective is checked in `fused.rs`.)

use anyhow::Result;
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use host_trainer::net::{orthogonal, NetShape, RecurrentNet};
use isa_core::rng::Rng;

/// `W^T W` (when `rows >= cols`) or `W W^T`, which orthogonality makes `gain^2 I`.
fn gram(w: &[f32], rows: usize, cols: usize) -> Vec<Vec<f64>> {
    let n = rows.min(cols);
    let at = |i: usize, j: usize| w[i * cols + j] as f64;
    (0..n)
        .map(|p| {
            (0..n)
                .map(|q| {
                    if rows >= cols {
                        (0..rows).map(|i| at(i, p) * at(i, q)).sum()
                    } else {
                        (0..cols).map(|j| at(p, j) * at(q, j)).sum()
                    }
                })
                .collect()
        })
        .collect()
}

#[test]
fn orthogonal_matrices_are_orthogonal() {
    for (rows, cols, gain) in [
        (36, 12, 1.0f32),
        (12, 28, 1.0),
        (5, 12, 0.01),
        (12, 12, 2.0),
    ] {
        let w = orthogonal(rows, cols, gain, &mut Rng::new(3));
        assert_eq!(w.len(), rows * cols);
        let g = gram(&w, rows, cols);
        for (p, row) in g.iter().enumerate() {
            for (q, &v) in row.iter().enumerate() {
                let expected = if p == q { (gain * gain) as f64 } else { 0.0 };
                assert!(
                    (v - expected).abs() < 1e-5 * (1.0 + expected),
                    "{rows}x{cols}: {v}"
                );
            }
        }
    }
}

#[test]
fn orthogonal_entry_statistics() {
    // Entries of a random orthogonal 256 x 64 matrix have mean 0 and variance 1 / 256.
    let w = orthogonal(256, 64, 1.0, &mut Rng::new(9));
    let n = w.len() as f64;
    let mean = w.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = w.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
    assert!(
        mean.abs() < 3.0 * (1.0 / 256.0f64).sqrt() / n.sqrt(),
        "mean {mean}"
    );
    assert!((var * 256.0 - 1.0).abs() < 0.02, "variance {var}");
    // Deterministic per seed, different across seeds.
    assert_eq!(w, orthogonal(256, 64, 1.0, &mut Rng::new(9)));
    assert_ne!(w, orthogonal(256, 64, 1.0, &mut Rng::new(10)));
}

fn net(varmap: &mut VarMap, head_gain: f32) -> Result<RecurrentNet> {
    let shape = NetShape {
        input: 7,
        hidden: 12,
        output: 5,
    };
    Ok(RecurrentNet::new(
        varmap,
        "actor",
        shape,
        head_gain,
        &mut Rng::new(1),
        &Device::Cpu,
    )?)
}

#[test]
fn parameters_have_stable_names_and_initial_values() -> Result<()> {
    let mut varmap = VarMap::new();
    net(&mut varmap, 0.01)?;
    let data = varmap.data().lock().unwrap();
    let mut names: Vec<&str> = data.keys().map(|k| k.as_str()).collect();
    names.sort();
    assert_eq!(
        names,
        [
            "actor.fc.bias",
            "actor.fc.weight",
            "actor.gru.bias_hh_l0",
            "actor.gru.bias_ih_l0",
            "actor.gru.weight_hh_l0",
            "actor.gru.weight_ih_l0",
            "actor.head.bias",
            "actor.head.weight",
            "actor.norm.bias",
            "actor.norm.weight",
        ]
    );
    for bias in [
        "actor.fc.bias",
        "actor.gru.bias_ih_l0",
        "actor.head.bias",
        "actor.norm.bias",
    ] {
        let v = data[bias].as_tensor().flatten_all()?.to_vec1::<f32>()?;
        assert!(v.iter().all(|&x| x == 0.0), "{bias} starts at zero");
    }
    let head = data["actor.head.weight"]
        .as_tensor()
        .flatten_all()?
        .to_vec1::<f32>()?;
    let g = gram(&head, 5, 12);
    assert!((g[0][0] - 1e-4).abs() < 1e-9, "head rows have norm 0.01");
    let norm = data["actor.norm.weight"].as_tensor().to_vec1::<f32>()?;
    assert!(norm.iter().all(|&x| x == 1.0));
    Ok(())
}

#[test]
fn layer_norm_feeds_the_head_only() -> Result<()> {
    let mut varmap = VarMap::new();
    let net = net(&mut varmap, 1.0)?;
    let dev = Device::Cpu;
    let x = Tensor::new(&[[1.0f32, 0.0, 2.0, -1.0, 0.5, 3.0, 0.0]], &dev)?;
    let h = net.zero_hidden(1)?;
    let (out, h1) = net.step(&x, &h)?;
    assert_eq!(out.dims(), [1, 5]);
    assert_eq!(h1.dims(), [1, 12]);
    // Scaling the LayerNorm changes the output, not the carried hidden state.
    varmap.set_one("actor.norm.weight", Tensor::full(2.0f32, 12, &dev)?)?;
    let (out2, h2) = net.step(&x, &h)?;
    assert_eq!(h1.to_vec2::<f32>()?, h2.to_vec2::<f32>()?);
    let (o1, o2) = (out.to_vec2::<f32>()?, out2.to_vec2::<f32>()?);
    assert!(o1[0].iter().zip(&o2[0]).any(|(a, b)| (a - b).abs() > 1e-4));
    Ok(())
}

#[test]
fn differentiable_layer_norm_matches_candles_fused_kernel() -> Result<()> {
    use candle_nn::Module;
    let dev = Device::Cpu;
    let x = Tensor::new(&[[1.0f32, -2.0, 0.5, 4.0], [0.0, 0.1, 0.2, 0.3]], &dev)?;
    let w = Tensor::new(&[1.0f32, 2.0, 0.5, -1.0], &dev)?;
    let b = Tensor::new(&[0.0f32, 0.1, -0.2, 0.3], &dev)?;
    let ours = host_trainer::net::layer_norm(&x, &w, &b)?;
    let fused = candle_nn::LayerNorm::new(w.clone(), b.clone(), 1e-5).forward(&x)?;
    let diff = (&ours - &fused)?.abs()?.max_all()?.to_scalar::<f32>()?;
    assert!(diff < 1e-5, "{diff}");
    Ok(())
}
