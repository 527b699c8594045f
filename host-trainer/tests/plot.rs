//! `isa plot`: the band over seeds, the smoothing, the groups, and a picture written.

use host_trainer::plot::{band, draw, group_runs, read_curve, smooth, table};

fn run(dir: &std::path::Path, rows: &[(u32, f32)]) {
    std::fs::create_dir_all(dir).unwrap();
    let mut csv = String::from("env_step,phase,test_success_rate,test_return\n");
    for (s, r) in rows {
        csv.push_str(&format!("{s},goal,{r},0\n"));
    }
    std::fs::write(dir.join("metrics.csv"), csv).unwrap();
}

#[test]
fn bands_smoothing_and_a_picture() {
    let root = std::env::temp_dir().join(format!("isa-plot-{}", std::process::id()));
    let (a, b) = (root.join("algo/s0"), root.join("algo/s1"));
    run(&a, &[(100, 0.0), (200, 0.5), (300, 1.0)]);
    run(&b, &[(150, 0.25), (300, 0.75)]);
    assert_eq!(
        group_runs(&root.join("algo")).unwrap(),
        vec![a.clone(), b.clone()]
    );
    assert_eq!(group_runs(&a).unwrap(), vec![a.clone()]);
    assert!(
        group_runs(&root).is_err(),
        "a folder of folders of runs is not a group"
    );
    let curves = vec![read_curve(&a).unwrap(), read_curve(&b).unwrap()];
    // On the union of steps, each run holding its last value (its first before it starts).
    let got = band(&curves);
    let want = [
        (100.0, 0.125, 0.0, 0.25),
        (150.0, 0.125, 0.0, 0.25),
        (200.0, 0.375, 0.25, 0.5),
        (300.0, 0.875, 0.75, 1.0),
    ];
    assert_eq!(got, want);
    assert_eq!(
        smooth(&curves[0], 2),
        vec![(100.0, 0.0), (200.0, 0.25), (300.0, 0.75)]
    );
    assert_eq!(smooth(&curves[0], 1), curves[0]);
    let out = root.join("curves.png");
    let groups = draw(&[root.join("algo"), a.clone()], "test", 1, &out).unwrap();
    assert_eq!(groups, vec![("algo".to_string(), 2), ("s0".to_string(), 1)]);
    let png = std::fs::read(&out).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // A malformed row is named.
    std::fs::write(a.join("metrics.csv"), "env_step,test_success_rate\n100,x\n").unwrap();
    let err = read_curve(&a).unwrap_err().to_string();
    assert!(err.contains("line 2"), "{err}");
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn the_table_gives_each_run_its_final_rate_and_first_step_at_0_9() {
    let root = std::env::temp_dir().join(format!("isa-plot-table-{}", std::process::id()));
    let (a, b, c) = (
        root.join("isa/seed-0"),
        root.join("isa/seed-1"),
        root.join("ippo/seed-0"),
    );
    run(&a, &[(100, 0.5), (200, 0.9375), (300, 0.875)]);
    std::fs::write(a.join("summary.json"), "{}").unwrap();
    run(&b, &[(100, 1.0), (1_500_000, 0.25)]);
    run(&c, &[(100, 0.0), (200, 0.0)]);
    std::fs::write(c.join("summary.json"), "{}").unwrap();
    // A run whose exploration policy's test reached 0.9 first.
    let d = root.join("explore/seed-0");
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(
        d.join("metrics.csv"),
        "env_step,phase,test_success_rate\n100,explore,1\n200,goal,0.5\n300,goal,0.9\n",
    )
    .unwrap();
    let got = table(&[root.join("isa"), root.join("ippo"), root.join("explore")]).unwrap();
    let want = "\
| group | run 1 | run 2 | mean final (finished runs) |
|---|---|---|---|
| isa | seed-0: 0.88, 0.9 at 0.2k | seed-1: 0.25, 0.9 at 0.1k (running, at 1.50M) | 0.88 (1 of 2) |
| ippo | seed-0: 0.00, 0.9 at never | | 0.00 (1 of 1) |
| explore | seed-0: 0.90, 0.9 at 0.1k (exploring; goal phase: 0.3k) (running, at 0.3k) | | - |
";
    assert_eq!(got, want);
    std::fs::remove_dir_all(&root).ok();
}
