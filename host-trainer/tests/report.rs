//! `isa report` on sweep folders written here (metrics, config and summary of each run, as
//! `isa train` writes them), so that every figure is known in advance.

use std::fs;
use std::path::{Path, PathBuf};

use host_trainer::config::TrainConfig;
use host_trainer::report::{self, ReportOptions};
use host_trainer::rliable::{self, Scores, AGGREGATES};
use isa_core::task::TaskId;

const HEADER: &str = "env_step,phase,test_success_rate,test_return,test_length,\
                      train_success_rate,policy_loss,value_loss,entropy,sps,goals";

fn folder(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("isa-report-{tag}-{}", std::process::id()));
    fs::remove_dir_all(&d).ok();
    fs::create_dir_all(&d).unwrap();
    d
}

/// A run of `task`/`method`/seed-`seed` in `dir` whose tests read `rates` at 1000, 2000, ...
/// env steps, with budget `budget`; `finished`: it wrote its summary.
fn run(
    dir: &Path,
    task: TaskId,
    method: &str,
    seed: u64,
    rates: &[f64],
    budget: usize,
    finished: bool,
) {
    let d = dir
        .join(task.name())
        .join(method)
        .join(format!("seed-{seed}"));
    fs::create_dir_all(&d).unwrap();
    let mut csv = format!("{HEADER}\n");
    for (k, r) in rates.iter().enumerate() {
        let step = 1000 * (k + 1);
        csv += &format!(
            "{step},goal,{r},{},{},0.5,0.1,0.2,1.5,{},3\n",
            r * 2.0,
            10 + k,
            500 + k
        );
    }
    fs::write(d.join("metrics.csv"), csv).unwrap();
    let mut cfg = TrainConfig::preset(task);
    cfg.total_steps = budget;
    fs::write(d.join("config.toml"), toml::to_string(&cfg).unwrap()).unwrap();
    if finished {
        let last = rates.last().unwrap();
        fs::write(
            d.join("summary.json"),
            format!("{{\"final_success_rate\": {last}, \"env_steps\": {budget}, \"error\": null}}"),
        )
        .unwrap();
    }
}

fn options(dir: &Path) -> ReportOptions {
    ReportOptions {
        dir: dir.to_path_buf(),
        out: dir.join("report"),
        reps: 500,
        curve_reps: 50,
        seed: 3,
        smooth: 1,
    }
}

/// Finals: navigation isa 1.0, 0.75, 0.5; ippo 0.0, 0.25, 0.0; shooting isa 0.875, 1.0,
/// 0.875; ippo 0.5, 0.0, 0.125.
fn two_tasks_two_methods(dir: &Path) {
    let finals = [
        (TaskId::Navigation, "isa", [1.0, 0.75, 0.5]),
        (TaskId::Navigation, "ippo", [0.0, 0.25, 0.0]),
        (TaskId::Shooting, "isa", [0.875, 1.0, 0.875]),
        (TaskId::Shooting, "ippo", [0.5, 0.0, 0.125]),
    ];
    for (task, method, f) in finals {
        for (seed, last) in f.iter().enumerate() {
            run(
                dir,
                task,
                method,
                seed as u64,
                &[0.0, last / 2.0, *last],
                3000,
                true,
            );
        }
    }
}

#[test]
fn the_report_holds_rliables_figures_of_the_final_success_rates() {
    let dir = folder("figures");
    two_tasks_two_methods(&dir);
    let r = report::report(&options(&dir)).unwrap();
    assert!(r.notes.is_empty(), "{:?}", r.notes);
    // The table's cell: the mean over seeds and its bootstrap interval of one task.
    let (task, cells) = &r.tasks[0];
    assert_eq!(*task, TaskId::Navigation);
    let isa = cells.iter().find(|c| c.method == "isa").unwrap();
    let want = rliable::bootstrap(
        &Scores::one_task(&[1.0, 0.75, 0.5]).unwrap(),
        &[rliable::mean],
        500,
        3,
    )
    .unwrap();
    assert_eq!(isa.estimate.unwrap(), want[0]);
    assert_eq!(isa.estimate.unwrap().point, 0.75);
    // The aggregates: rliable's metrics of the runs x tasks matrix (navigation, shooting).
    let isa_scores = Scores::new(&[vec![1.0, 0.875], vec![0.75, 1.0], vec![0.5, 0.875]]).unwrap();
    let stats: Vec<fn(&Scores) -> f64> = AGGREGATES.iter().map(|a| a.1).collect();
    let want = rliable::bootstrap(&isa_scores, &stats, 500, 3).unwrap();
    let (m, got) = r.aggregates.iter().find(|a| a.0 == "isa").unwrap();
    assert_eq!(m, "isa");
    assert_eq!(got, &want);
    // IQM of the 6 scores: sorted 0.5, 0.75, 0.875, 0.875, 1, 1; one cut from each end.
    assert!((got[1].point - (0.75 + 0.875 + 0.875 + 1.0) / 4.0).abs() < 1e-12);
    // P(ippo > isa): ippo wins no pair on either task.
    let (x, y, p) = &r.improvements[0];
    assert_eq!((x.as_str(), y.as_str()), ("ippo", "isa"));
    assert_eq!(p.point, 0.0);
    let out = dir.join("report");
    for f in [
        "report.md",
        "report.json",
        "marl-eval.json",
        "navigation.png",
        "shooting.png",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let md = fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("| isa | 3000 | 3 of 3 | 0.750 ["), "{md}");
}

#[test]
fn marl_eval_json_has_its_layout() {
    let dir = folder("marl");
    two_tasks_two_methods(&dir);
    report::report(&options(&dir)).unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(dir.join("report/marl-eval.json")).unwrap())
            .unwrap();
    // environment -> task -> algorithm -> run -> step_k
    let run = &v["grid"]["navigation"]["isa"]["run_1"];
    assert_eq!(run["step_0"]["step_count"], 1000);
    assert_eq!(run["step_2"]["step_count"], 3000);
    assert_eq!(run["step_2"]["success_rate"], serde_json::json!([0.75]));
    assert_eq!(run["step_2"]["return"], serde_json::json!([1.5]));
    assert_eq!(
        run["absolute_metrics"]["success_rate"],
        serde_json::json!([0.75])
    );
    assert_eq!(v["grid"]["shooting"]["ippo"].as_object().unwrap().len(), 3);
}

#[test]
fn seeds_of_different_budgets_are_not_averaged() {
    let dir = folder("budgets");
    run(&dir, TaskId::Navigation, "isa", 0, &[0.5, 1.0], 2000, true);
    run(
        &dir,
        TaskId::Navigation,
        "isa",
        1,
        &[0.5, 1.0, 1.0],
        3000,
        true,
    );
    let r = report::report(&options(&dir)).unwrap();
    let cell = &r.tasks[0].1[0];
    assert!(cell.estimate.is_none());
    assert!(
        cell.not_averaged
            .as_deref()
            .unwrap()
            .contains("budgets differ (seed 0: 2000, seed 1: 3000)"),
        "{cell:?}"
    );
    assert!(r.aggregates.is_empty());
    let md = r.markdown(500);
    assert!(md.contains("not averaged: budgets differ"), "{md}");
}

#[test]
fn methods_of_different_budgets_are_not_compared() {
    let dir = folder("methods");
    for s in 0..2 {
        run(&dir, TaskId::Navigation, "isa", s, &[1.0], 2000, true);
        run(&dir, TaskId::Navigation, "ippo", s, &[0.0], 4000, true);
    }
    let r = report::report(&options(&dir)).unwrap();
    assert!(r.aggregates.is_empty() && r.improvements.is_empty());
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("different budgets (ippo: 4000, isa: 2000)")),
        "{:?}",
        r.notes
    );
}

#[test]
fn methods_on_different_tasks_get_no_aggregate() {
    let dir = folder("tasks");
    for s in 0..2 {
        run(&dir, TaskId::Navigation, "isa", s, &[1.0], 2000, true);
        run(&dir, TaskId::Navigation, "ippo", s, &[0.0], 2000, true);
        run(&dir, TaskId::Shooting, "isa", s, &[1.0], 2000, true);
    }
    let r = report::report(&options(&dir)).unwrap();
    assert!(r.aggregates.is_empty());
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("ippo has no averaged runs on shooting")),
        "{:?}",
        r.notes
    );
}

#[test]
fn a_run_of_another_task_and_unfinished_runs_are_left_out() {
    let dir = folder("others");
    run(&dir, TaskId::Navigation, "isa", 0, &[1.0], 2000, true);
    run(&dir, TaskId::Navigation, "isa", 1, &[0.0], 2000, true);
    run(&dir, TaskId::Navigation, "isa", 2, &[0.25], 2000, false);
    // Seed 1's own scope report says it is a shooting run.
    let s1 = dir.join("navigation/isa/seed-1");
    fs::write(s1.join("scope.json"), r#"{"config": {"task": "shooting"}}"#).unwrap();
    let r = report::report(&options(&dir)).unwrap();
    assert!(
        r.notes.iter().any(|n| n.contains("is a run of shooting")),
        "{:?}",
        r.notes
    );
    let cell = &r.tasks[0].1[0];
    assert_eq!(cell.finals, vec![(0, 1.0)]);
    assert_eq!(cell.unfinished, vec![(2, 1000)]);
    assert!(r.markdown(500).contains("2: running, at 1000"));
}

#[test]
fn a_folder_without_a_sweep_is_refused() {
    let dir = folder("empty");
    fs::create_dir_all(dir.join("something")).unwrap();
    let e = report::report(&options(&dir)).unwrap_err().to_string();
    assert!(e.contains("holds no sweep"), "{e}");
}

#[test]
fn each_run_gets_an_event_file_of_its_scalars() {
    let dir = folder("events");
    run(&dir, TaskId::Navigation, "isa", 0, &[0.25, 0.5], 2000, true);
    report::report(&options(&dir)).unwrap();
    let f = dir
        .join("report/tensorboard/navigation/isa/seed-0")
        .join(host_trainer::tensorboard::EVENT_FILE);
    let bytes = fs::read(f).unwrap();
    // Three records (the version, two steps), each framed with checked lengths and CRCs.
    let mut at = 0;
    let mut records = 0;
    while at < bytes.len() {
        let len = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
        let crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap());
        assert_eq!(
            crc,
            host_trainer::tensorboard::masked_crc32c(&bytes[at..at + 8])
        );
        let data = &bytes[at + 12..at + 12 + len];
        let crc = u32::from_le_bytes(bytes[at + 12 + len..at + 16 + len].try_into().unwrap());
        assert_eq!(crc, host_trainer::tensorboard::masked_crc32c(data));
        at += 16 + len;
        records += 1;
    }
    assert_eq!(records, 3);
}

#[test]
fn the_sample_efficiency_table_gives_the_quartiles_of_each_milestone() {
    let dir = folder("efficiency");
    // Seed 0 reaches 0.5 at 2,000 and 0.9 at 3,000; seeds 1 and 2 reach 0.5 at 3,000 and
    // never 0.9. Phase C starts at 1,500, 500 and never.
    let rates: [&[f64]; 3] = [&[0.0, 0.5, 1.0], &[0.0, 0.375, 0.75], &[0.0, 0.25, 0.5]];
    for (seed, (r, phase)) in rates.iter().zip([Some(1500), Some(500), None]).enumerate() {
        run(&dir, TaskId::Unlock, "isa", seed as u64, r, 3000, true);
        let p = dir.join(format!("unlock/isa/seed-{seed}/summary.json"));
        let mut v: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(&p).unwrap()).unwrap();
        v["goal_phase_step"] = serde_json::json!(phase);
        fs::write(&p, v.to_string()).unwrap();
    }
    let r = report::report(&options(&dir)).unwrap();
    let e = r.tasks[0].1[0].efficiency.clone().unwrap();
    assert_eq!(e.runs, 3);
    // Sorted [500, 1500, never]: numpy's quartiles 1000, 1500, never.
    assert_eq!(e.goal_phase, [Some(1000.0), Some(1500.0), None]);
    assert_eq!(e.at_0_5, [Some(2500.0), Some(3000.0), Some(3000.0)]);
    assert_eq!(e.at_0_9, [None, None, None]);
    assert_eq!(e.reached_0_9, 1);
    assert_eq!(e.final_rate[1], Some(0.75));
    let md = fs::read_to_string(dir.join("report/report.md")).unwrap();
    assert!(
        md.contains("| unlock | isa | 3 | 1500 [1000, never] | 3000 [2500, 3000] | never [never, never] | never [never, never] | 1 of 3 |"),
        "{md}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(dir.join("report/report.json")).unwrap()).unwrap();
    let se = &json["tasks"]["unlock"]["isa"]["sample_efficiency"];
    assert_eq!(se["goal_phase_step"]["median"], 1500.0);
    assert!(se["first_step_at_0_9"]["median"].is_null());
}

#[test]
fn the_readme_study_table_is_what_isa_report_says_of_results_study_grid() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let runs = report::read_sweep(&root.join("results/study-grid")).unwrap();
    // The sample-efficiency table depends on no resampling: few resamples will do.
    let md = report::analyse(&runs, 20, 0).unwrap().markdown(20);
    let start = md
        .find("| task | method | runs |")
        .expect("a sample-efficiency table");
    let table = &md[start..start + md[start..].find("\n\n").unwrap()];
    let readme = fs::read_to_string(root.join("host-trainer/README.md")).unwrap();
    assert!(
        readme.contains(table),
        "host-trainer/README.md's study table is not `isa report results/study-grid`'s:\n{table}"
    );
}
