//! The policy file: round trip, every refusal, capacities, the checksum's reference value, and
//! the forward pass and action choice against hand-worked values.

use isa_core::env::ActionMask;
use isa_core::policy::{
    crc32, encode, param_layout, AgentState, Policy, PolicyError, PolicyFile, PolicyHeader,
    PolicyKind, HEADER_LEN, PAD,
};
use isa_core::rng::Rng;
use isa_core::task::TaskId;

fn header() -> PolicyHeader {
    PolicyHeader {
        task: TaskId::Navigation.into(),
        kind: PolicyKind::GoalConditioned,
        n_agents: 2,
        n_actions: 5,
        obs_dim: 6,
        input: 6 + 5 + 2 + 3,
        hidden: 4,
        goal_len: 3,
        state_dim: 8,
        n_goals: 2,
    }
}

/// A valid file: indices, goals and weights all distinct so that a mix-up shows.
fn file(h: &PolicyHeader) -> (Vec<u8>, Vec<u16>, Vec<f32>, Vec<f32>) {
    let indices = vec![0, 1, 4, 2, 3, PAD];
    let goals: Vec<f32> = (0..h.n_goals * h.state_dim)
        .map(|k| k as f32 + 0.5)
        .collect();
    let weights: Vec<f32> = (0..h.param_count())
        .map(|k| ((k * 37 % 101) as f32 - 50.0) / 100.0)
        .collect();
    let mut out = vec![0u8; h.file_len()];
    encode(h, &indices, &goals, &weights, &mut out).unwrap();
    (out, indices, goals, weights)
}

/// Recomputes the checksum after an edit.
fn reseal(bytes: &mut [u8]) {
    let n = bytes.len();
    let crc = crc32(&bytes[..n - 4]);
    bytes[n - 4..].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn crc32_matches_the_reference_check_value() {
    assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    assert_eq!(crc32(b""), 0);
}

#[test]
fn a_file_round_trips() {
    let h = header();
    let (bytes, _, goals, weights) = file(&h);
    assert_eq!(bytes.len(), h.file_len());
    assert_eq!(h.file_len_u64(), h.file_len() as u64);
    assert_eq!(&bytes[..8], b"ISAPOLCY");
    let f = PolicyFile::parse(&bytes).unwrap();
    assert_eq!(*f.header(), h);
    assert_eq!(f.weights().collect::<Vec<_>>(), weights);
    let mut g = vec![0.0; h.state_dim];
    f.goal(1, &mut g).unwrap();
    assert_eq!(g, goals[h.state_dim..]);
    // Agent 0's goal takes state values 0, 1, 4; agent 1's 2, 3 and a padding 0.
    let state: Vec<f32> = (0..8).map(|k| 10.0 + k as f32).collect();
    let mut gi = [0.0f32; 3];
    f.individual_goal(0, &state, &mut gi).unwrap();
    assert_eq!(gi, [10.0, 11.0, 14.0]);
    f.individual_goal(1, &state, &mut gi).unwrap();
    assert_eq!(gi, [12.0, 13.0, 0.0]);
    assert_eq!(
        f.individual_goal(2, &state, &mut gi),
        Err(PolicyError::Agent(2))
    );
    assert_eq!(
        f.goal(2, &mut g),
        Err(PolicyError::Len {
            what: "goal index",
            expected: 2,
            got: 2
        })
    );
    let names: Vec<&str> = param_layout(16, 4, 5).iter().map(|p| p.0).collect();
    assert_eq!(names[0], "fc.weight");
    assert_eq!(names[9], "head.bias");
    for (i, hd, a) in [(16, 4, 5), (50, 64, 9), (1, 1, 1)] {
        let sum: usize = param_layout(i, hd, a).iter().map(|p| p.1).sum();
        assert_eq!(isa_core::policy::param_count(i, hd, a), sum);
    }
}

#[test]
fn every_problem_is_its_own_error() {
    let h = header();
    let (good, ..) = file(&h);
    let n = good.len();
    assert_eq!(
        PolicyFile::parse(&good[..10]).unwrap_err(),
        PolicyError::Truncated {
            needed: HEADER_LEN + 4,
            got: 10
        }
    );
    assert_eq!(
        PolicyFile::parse(&good[..n - 1]).unwrap_err(),
        PolicyError::Truncated {
            needed: n,
            got: n - 1
        }
    );
    let mut long = good.clone();
    long.push(0);
    assert_eq!(
        PolicyFile::parse(&long).unwrap_err(),
        PolicyError::TrailingBytes {
            expected: n,
            got: n + 1
        }
    );
    let mut b = good.clone();
    b[0] = b'X';
    assert_eq!(PolicyFile::parse(&b).unwrap_err(), PolicyError::BadMagic);
    // (Version 4 was refused here until it became the scenario file's f32 format: see
    // `version_4_records_the_scenario_file`.)
    for version in [0u16, 6, 0x0101] {
        let mut b = good.clone();
        b[8..10].copy_from_slice(&version.to_le_bytes());
        assert_eq!(
            PolicyFile::parse(&b).unwrap_err(),
            PolicyError::UnsupportedVersion(version)
        );
    }
    // Version 3 is the int8 format: refused by name, before its checksum is read.
    let mut b = good.clone();
    b[8..10].copy_from_slice(&3u16.to_le_bytes());
    assert_eq!(PolicyFile::parse(&b).unwrap_err(), PolicyError::Quantized);
    let mut b = good.clone();
    b[10] = 9;
    assert_eq!(
        PolicyFile::parse(&b).unwrap_err(),
        PolicyError::UnknownTask(9)
    );
    let mut b = good.clone();
    b[11] = 7;
    assert_eq!(
        PolicyFile::parse(&b).unwrap_err(),
        PolicyError::UnknownKind(7)
    );
    // One flipped bit in the weights.
    let mut b = good.clone();
    b[n - 10] ^= 0x10;
    assert!(matches!(
        PolicyFile::parse(&b).unwrap_err(),
        PolicyError::Checksum { .. }
    ));
    // A goal index beyond the state, with a valid checksum.
    let mut b = good.clone();
    b[HEADER_LEN..HEADER_LEN + 2].copy_from_slice(&8u16.to_le_bytes());
    reseal(&mut b);
    assert_eq!(
        PolicyFile::parse(&b).unwrap_err(),
        PolicyError::GoalIndex { agent: 0, index: 8 }
    );
    // An input length that does not add up (encode refuses it too).
    let mut bad = h;
    bad.input += 1;
    let mut out = vec![0u8; bad.file_len()];
    let weights = vec![0.0; bad.param_count()];
    let goals = vec![0.0; bad.n_goals * bad.state_dim];
    assert!(matches!(
        encode(&bad, &[0; 6], &goals, &weights, &mut out),
        Err(PolicyError::Inconsistent(_))
    ));
    let mut b = good.clone();
    b[18..20].copy_from_slice(&17u16.to_le_bytes());
    b.extend_from_slice(&[0; 16]); // the 4 more fc weights a 17-wide input has
    reseal(&mut b);
    assert!(matches!(
        PolicyFile::parse(&b).unwrap_err(),
        PolicyError::Inconsistent(_)
    ));
}

/// A NaN or an infinity under a valid checksum is refused by the parser (weights and goals),
/// and `encode` will not write one.
#[test]
fn a_value_that_is_not_finite_is_refused() {
    let h = header();
    let (good, indices, goals, weights) = file(&h);
    let goals_at = HEADER_LEN + 2 * h.n_agents * h.goal_len;
    let weights_at = goals_at + 4 * h.n_goals * h.state_dim;
    for (at, what, index, v) in [
        (weights_at + 4 * 7, "weight", 7, f32::NAN),
        (weights_at, "weight", 0, f32::INFINITY),
        (goals_at + 4 * 3, "goal value", 3, f32::NEG_INFINITY),
    ] {
        let mut b = good.clone();
        b[at..at + 4].copy_from_slice(&v.to_le_bytes());
        reseal(&mut b);
        let err = PolicyFile::parse(&b).unwrap_err();
        assert_eq!(err, PolicyError::NotFinite { what, index });
        assert_eq!(
            err.to_string(),
            format!("policy {what} {index} is not a finite number")
        );
    }
    let mut out = vec![0u8; h.file_len()];
    let mut w = weights.clone();
    w[5] = f32::NAN;
    assert_eq!(
        encode(&h, &indices, &goals, &w, &mut out).unwrap_err(),
        PolicyError::NotFinite {
            what: "weight",
            index: 5
        }
    );
    let mut g = goals.clone();
    g[1] = f32::INFINITY;
    assert_eq!(
        encode(&h, &indices, &g, &weights, &mut out).unwrap_err(),
        PolicyError::NotFinite {
            what: "goal value",
            index: 1
        }
    );
}

/// Version 2 names every built-in task; a version-1 file (the same layout, grid codes only)
/// still reads, and a skirmish code in one is an unknown task, as is any code above 7.
#[test]
fn version_2_names_skirmishes_and_version_1_still_reads() {
    let (good, _, _, weights) = file(&header());
    assert_eq!(u16::from_le_bytes([good[8], good[9]]), 2);
    assert_eq!(PolicyFile::parse(&good).unwrap().version(), 2);
    for task in TaskId::ALL {
        let h = PolicyHeader {
            task: task.into(),
            ..header()
        };
        let (bytes, ..) = file(&h);
        assert_eq!(bytes[10], task.code());
        let f = PolicyFile::parse(&bytes).unwrap();
        assert_eq!(f.header().task, task);
        // The same bytes as version 1: read for a grid task, an unknown task otherwise.
        let mut v1 = bytes.clone();
        v1[8..10].copy_from_slice(&1u16.to_le_bytes());
        reseal(&mut v1);
        match task.grid_kind() {
            Some(_) => {
                let f1 = PolicyFile::parse(&v1).unwrap();
                assert_eq!((f1.version(), *f1.header()), (1, h));
                assert_eq!(f1.weights().collect::<Vec<_>>(), weights);
            }
            None => assert_eq!(
                PolicyFile::parse(&v1).unwrap_err(),
                PolicyError::UnknownTask(task.code())
            ),
        }
    }
    for code in [8u8, 200, 255] {
        let mut b = good.clone();
        b[10] = code;
        reseal(&mut b);
        assert_eq!(
            PolicyFile::parse(&b).unwrap_err(),
            PolicyError::UnknownTask(code)
        );
    }
    let e = PolicyError::WrongTask {
        expected: TaskId::Navigation.into(),
        found: TaskId::M3.into(),
    };
    assert_eq!(e.to_string(), "policy was trained on 3m, not navigation");
}

/// A policy of a scenario file: version 4, task code 8 and the 40-byte record (name, hash)
/// after the header; every later section moved by 40 bytes, nothing else changed. The
/// record's name and the pairing of version and code are checked.
#[test]
fn version_4_records_the_scenario_file() {
    use isa_core::policy::{SCENARIO_CODE, SCENARIO_RECORD_LEN, SCENARIO_VERSION};
    use isa_core::skirmish::scenario::fnv1a64;
    use isa_core::skirmish::{Scenario, ScenarioTag};
    use isa_core::task::{PolicyTask, TaskDef};
    let text = "name = duel\nlimit = 20\nattack = 10 16\nally = 1 marine at 10 16\nenemy = 1 marine at 16 16\n";
    let s = Scenario::parse(text).unwrap();
    let tag = ScenarioTag::of(&s, text.as_bytes());
    assert_eq!((tag.name(), tag.hash()), ("duel", fnv1a64(text.as_bytes())));
    let builtin = header();
    let h = PolicyHeader {
        task: PolicyTask::Scenario(tag),
        ..builtin
    };
    assert_eq!(h.file_len(), builtin.file_len() + SCENARIO_RECORD_LEN);
    assert_eq!(h.file_len_u64(), h.file_len() as u64);
    let (bytes, _, goals, weights) = file(&h);
    let (old, ..) = file(&builtin);
    assert_eq!(u16::from_le_bytes([bytes[8], bytes[9]]), SCENARIO_VERSION);
    assert_eq!(bytes[10], SCENARIO_CODE);
    let mut name = [0u8; 32];
    name[..4].copy_from_slice(b"duel");
    assert_eq!(bytes[28..60], name);
    assert_eq!(bytes[60..68], tag.hash().to_le_bytes());
    // The rest is the version-2 file's, 40 bytes later (the checksum aside).
    assert_eq!(bytes[11..28], old[11..28]);
    assert_eq!(bytes[68..bytes.len() - 4], old[28..old.len() - 4]);
    let f = PolicyFile::parse(&bytes).unwrap();
    assert_eq!((*f.header(), f.version()), (h, 4));
    assert_eq!(f.weights().collect::<Vec<_>>(), weights);
    let mut g = vec![0.0; h.state_dim];
    f.goal(1, &mut g).unwrap();
    assert_eq!(g, goals[h.state_dim..]);
    assert_eq!(
        h.task.to_string(),
        format!("scenario duel (fnv1a64 {:016x})", tag.hash())
    );
    // The executor's view of the file: the same tag from the same bytes, another from others.
    let def = TaskDef::from_scenario_text(text).unwrap();
    assert_eq!(def.policy_task(), h.task);
    let other = TaskDef::from_scenario_text(&text.replace("limit = 20", "limit = 21")).unwrap();
    assert_ne!(other.policy_task(), h.task);
    // Version 4 names only code 8, and code 8 only versions 4 and 5.
    let mut b = bytes.clone();
    b[10] = 3;
    reseal(&mut b);
    assert_eq!(
        PolicyFile::parse(&b).unwrap_err(),
        PolicyError::UnknownTask(3)
    );
    let mut b = old.clone();
    b[8..10].copy_from_slice(&SCENARIO_VERSION.to_le_bytes());
    reseal(&mut b);
    assert_eq!(
        PolicyFile::parse(&b).unwrap_err(),
        PolicyError::UnknownTask(0)
    );
    // A name the format refuses, or bytes after its end, is inconsistent.
    for (at, byte) in [(28, 0u8), (29, b'!'), (40, b'x')] {
        let mut b = bytes.clone();
        b[at] = byte;
        reseal(&mut b);
        assert!(
            matches!(PolicyFile::parse(&b), Err(PolicyError::Inconsistent(_))),
            "byte {at}"
        );
    }
    // Too short for the record.
    assert_eq!(
        PolicyFile::parse(&bytes[..50]).unwrap_err(),
        PolicyError::Truncated {
            needed: 72,
            got: 50
        }
    );
}

#[test]
fn capacities_are_checked_on_load() {
    let h = header();
    let (bytes, ..) = file(&h);
    let f = PolicyFile::parse(&bytes).unwrap();
    assert!(Policy::<1024, 16, 32>::load(&f).is_ok());
    assert_eq!(
        Policy::<1024, 3, 32>::load(&f).unwrap_err(),
        PolicyError::Capacity {
            what: "hidden size",
            got: 4,
            max: 3
        }
    );
    assert!(matches!(
        Policy::<100, 16, 32>::load(&f).unwrap_err(),
        PolicyError::Capacity {
            what: "parameter count",
            ..
        }
    ));
    assert!(matches!(
        Policy::<1024, 16, 8>::load(&f).unwrap_err(),
        PolicyError::Capacity {
            what: "input length",
            ..
        }
    ));
}

/// A 1-input, 1-unit, 2-action network worked by hand (in f64).
#[test]
fn forward_pass_matches_a_hand_worked_step() {
    let h = PolicyHeader {
        task: TaskId::Unlock.into(),
        kind: PolicyKind::Exploration,
        n_agents: 1,
        n_actions: 2,
        obs_dim: 1,
        input: 4,
        hidden: 1,
        goal_len: 0,
        state_dim: 4,
        n_goals: 0,
    };
    // fc (1x4, 1), w_ih (3x1), w_hh (3x1), b_ih (3), b_hh (3), ln (1, 1), head (2x1, 2)
    let weights = [
        0.5, 0.1, -0.2, 0.3, 0.05, // fc
        0.4, -0.6, 0.9, // w_ih (r, z, n)
        0.2, 0.3, -0.5, // w_hh
        0.01, 0.02, 0.03, // b_ih
        -0.01, 0.04, 0.05, // b_hh
        1.5, 0.25, // ln
        2.0, -1.0, // head weight
        0.1, 0.2, // head bias
    ];
    assert_eq!(weights.len(), h.param_count());
    let mut bytes = vec![0u8; h.file_len()];
    encode(&h, &[], &[], &weights, &mut bytes).unwrap();
    let p = Policy::<64, 4, 8>::load(&PolicyFile::parse(&bytes).unwrap()).unwrap();
    let mut st = AgentState::<4>::default();
    st.hidden[0] = 0.7;
    st.prev_action = Some(1);
    let mut input = [0.0f32; 4];
    p.write_input(0, &st, &[2.0], &[], &mut input).unwrap();
    assert_eq!(input, [2.0, 0.0, 1.0, 1.0]);
    let mut logits = [0.0f32; 2];
    p.forward(&mut st, &input, &mut logits).unwrap();

    let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
    let x = [2.0f64, 0.0, 1.0, 1.0];
    let w: Vec<f64> = weights.iter().map(|&v| v as f64).collect();
    let z = (w[0] * x[0] + w[1] * x[1] + w[2] * x[2] + w[3] * x[3] + w[4]).max(0.0);
    let hp = 0.7f64;
    let r = sig(w[5] * z + w[11] + w[8] * hp + w[14]);
    let u = sig(w[6] * z + w[12] + w[9] * hp + w[15]);
    let n = (w[7] * z + w[13] + r * (w[10] * hp + w[16])).tanh();
    let h1 = (1.0 - u) * n + u * hp;
    // LayerNorm over one unit: the centred value is 0, so y is the bias.
    let y = w[18];
    let want = [w[19] * y + w[21], w[20] * y + w[22]];
    assert!(
        (st.hidden[0] as f64 - h1).abs() < 1e-6,
        "{} vs {h1}",
        st.hidden[0]
    );
    for (got, want) in logits.iter().zip(want) {
        assert!((*got as f64 - want).abs() < 1e-6, "{got} vs {want}");
    }
}

#[test]
fn actions_respect_the_mask_and_sample_the_softmax() {
    let h = header();
    let (bytes, ..) = file(&h);
    let p = Policy::<1024, 16, 32>::load(&PolicyFile::parse(&bytes).unwrap()).unwrap();
    let input: Vec<f32> = (0..h.input).map(|k| (k as f32 * 0.3).sin()).collect();
    let mut logits = [0.0f32; 5];
    p.forward(&mut AgentState::default(), &input, &mut logits)
        .unwrap();
    let argmax = |mask: u32| {
        (0..5)
            .filter(|&a| mask >> a & 1 == 1)
            .max_by(|&a, &b| logits[a].total_cmp(&logits[b]).then(b.cmp(&a)))
            .unwrap()
    };
    for mask in [0b11111u32, 0b00110, 0b10001, 0b01000] {
        let mut st = AgentState::<16>::default();
        let a = p.act(&mut st, &input, ActionMask(mask), None).unwrap();
        assert_eq!(a as usize, argmax(mask), "mask {mask:05b}");
        assert_eq!(st.prev_action, Some(a));
    }
    let mut st = AgentState::<16>::default();
    assert_eq!(p.act(&mut st, &input, ActionMask(0), None).unwrap(), 0);
    // Sampling: frequencies follow the masked softmax.
    let mask = 0b10111u32;
    let allowed: Vec<usize> = (0..5).filter(|&a| mask >> a & 1 == 1).collect();
    let z: f64 = allowed.iter().map(|&a| (logits[a] as f64).exp()).sum();
    let mut counts = [0usize; 5];
    let mut rng = Rng::new(3);
    let draws = 20_000;
    for _ in 0..draws {
        let mut st = AgentState::<16>::default();
        let a = p
            .act(&mut st, &input, ActionMask(mask), Some(&mut rng))
            .unwrap();
        counts[a as usize] += 1;
    }
    assert_eq!(counts[3], 0, "a masked action is never drawn");
    for &a in &allowed {
        let want = (logits[a] as f64).exp() / z;
        let got = counts[a] as f64 / draws as f64;
        assert!((got - want).abs() < 0.015, "action {a}: {got} vs {want}");
    }
}

#[test]
fn inputs_are_checked() {
    let h = header();
    let (bytes, ..) = file(&h);
    let p = Policy::<1024, 16, 32>::load(&PolicyFile::parse(&bytes).unwrap()).unwrap();
    let st = AgentState::<16>::default();
    let mut out = vec![0.0; h.input];
    assert_eq!(
        p.write_input(0, &st, &[0.0; 5], &[0.0; 3], &mut out),
        Err(PolicyError::Len {
            what: "observation",
            expected: 6,
            got: 5
        })
    );
    assert_eq!(
        p.write_input(0, &st, &[0.0; 6], &[], &mut out),
        Err(PolicyError::Len {
            what: "goal",
            expected: 3,
            got: 0
        })
    );
    assert_eq!(
        p.write_input(5, &st, &[0.0; 6], &[0.0; 3], &mut out),
        Err(PolicyError::Agent(5))
    );
    let mut st = AgentState::<16>::default();
    assert!(p.forward(&mut st, &out[1..], &mut [0.0; 5]).is_err());
    assert!(p.forward(&mut st, &out, &mut [0.0; 4]).is_err());
}

/// A header whose length overflows 32-bit arithmetic is refused as truncated, not wrapped.
#[test]
fn huge_headers_are_truncated_not_wrapped() {
    let h = PolicyHeader {
        task: TaskId::Navigation.into(),
        kind: PolicyKind::GoalConditioned,
        n_agents: 2,
        n_actions: 5,
        obs_dim: 10,
        input: 1017,
        hidden: 1,
        goal_len: 1000,
        state_dim: 65534,
        n_goals: 32769,
    };
    assert!(h.file_len_u64() > u32::MAX as u64);
    let mut bytes = vec![0u8; 8192];
    bytes[..8].copy_from_slice(b"ISAPOLCY");
    bytes[8..10].copy_from_slice(&1u16.to_le_bytes());
    for (k, v) in [2u16, 5, 10, 1017, 1, 1000, 65534, 32769]
        .iter()
        .enumerate()
    {
        bytes[12 + 2 * k..14 + 2 * k].copy_from_slice(&v.to_le_bytes());
    }
    assert!(matches!(
        PolicyFile::parse(&bytes),
        Err(PolicyError::Truncated { got: 8192, .. })
    ));
}
