//! The README's results are `isa report`'s, regenerated from `results/`: every block
//! `<!-- isa report DIR [OPTIONS] -->` ... `<!-- end of isa report -->` holds the `report.md`
//! that `isa report DIR [OPTIONS]` writes today (its headings two levels down, under the
//! README's own), and every picture of `DIR/report/` the README shows is the one that report
//! draws, byte for byte.
//!
//! After new results: `UPDATE_README=1 cargo test -p host-trainer --test readme` rewrites
//! the blocks and `DIR/report/` (report.md, report.json and the pictures the README shows)
//! from the regenerated reports; review the diff and commit it.

use std::fs;
use std::path::{Path, PathBuf};

mod common;
use common::isa;

const BEGIN: &str = "<!-- isa report ";
const END: &str = "<!-- end of isa report -->";

/// The files of a report folder that are committed beside its runs, with the pictures the
/// README shows (not marl-eval.json nor the TensorBoard event files: large, and any report
/// regenerates them).
const KEPT: [&str; 2] = ["report.md", "report.json"];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// One report block of the README: where its body starts and ends (byte offsets) and the
/// arguments of its `isa report` (the folder first).
#[derive(Debug)]
struct Block {
    body: std::ops::Range<usize>,
    args: Vec<String>,
}

/// The README's report blocks, in order; a block without its end marker is an error.
fn blocks(readme: &str) -> Result<Vec<Block>, String> {
    let mut out = Vec::new();
    let mut at = 0;
    while let Some(i) = readme[at..].find(BEGIN) {
        let start = at + i;
        let line_end = readme[start..]
            .find("-->")
            .map(|j| start + j)
            .ok_or("a report marker without its -->")?;
        let args: Vec<String> = readme[start + BEGIN.len()..line_end]
            .split_whitespace()
            .map(String::from)
            .collect();
        if args.is_empty() {
            return Err(format!("the report marker at byte {start} names no folder"));
        }
        let body_start = line_end + "-->".len();
        let end = readme[body_start..]
            .find(END)
            .map(|j| body_start + j)
            .ok_or_else(|| format!("the report block of {} has no `{END}`", args[0]))?;
        out.push(Block {
            body: body_start..end,
            args,
        });
        at = end + END.len();
    }
    Ok(out)
}

/// `report.md` as the README shows it: its headings two levels down (`## 3m`: `#### 3m`),
/// between blank lines.
fn as_shown(report_md: &str) -> String {
    let lines: Vec<String> = report_md
        .trim_end()
        .lines()
        .map(|l| {
            if l.starts_with('#') {
                format!("##{l}")
            } else {
                l.to_string()
            }
        })
        .collect();
    format!("\n\n{}\n\n", lines.join("\n"))
}

/// The pictures of `dir/report/` the README links to (`![...](dir/report/NAME.png)`).
fn pictures<'a>(readme: &'a str, dir: &str) -> Vec<&'a str> {
    let prefix = format!("]({dir}/report/");
    readme
        .match_indices(&prefix)
        .filter_map(|(i, _)| {
            let from = i + prefix.len();
            let len = readme[from..].find(')')?;
            Some(&readme[from..from + len])
        })
        .collect()
}

/// Runs `isa report` for `block` into a scratch folder and returns the folder.
fn regenerate(block: &Block, k: usize) -> PathBuf {
    let out = std::env::temp_dir().join(format!("isa-readme-{}-{k}", std::process::id()));
    fs::remove_dir_all(&out).ok();
    let dir = root().join(&block.args[0]);
    let (d, o) = (dir.to_str().unwrap(), out.to_str().unwrap());
    let mut args = vec!["report", d, "--out", o];
    args.extend(block.args[1..].iter().map(String::as_str));
    let run = isa(&args, "");
    assert!(
        run.status.success(),
        "isa report {}: {}",
        block.args.join(" "),
        String::from_utf8_lossy(&run.stderr)
    );
    out
}

fn copy_report(from: &Path, to: &Path, pictures: &[&str]) {
    fs::create_dir_all(to).unwrap();
    for name in KEPT.iter().copied().chain(pictures.iter().copied()) {
        fs::copy(from.join(name), to.join(name))
            .unwrap_or_else(|e| panic!("copying {name} to {}: {e}", to.display()));
    }
}

#[test]
fn the_readme_results_are_isa_reports_of_results() {
    let path = root().join("README.md");
    let readme = fs::read_to_string(&path).unwrap();
    let blocks = blocks(&readme).unwrap();
    assert!(!blocks.is_empty(), "the README shows no `isa report` block");
    let update = std::env::var_os("UPDATE_README").is_some();
    let mut updated = readme.clone();
    // Back to front, so that the earlier blocks' offsets hold while later ones change.
    for (k, block) in blocks.iter().enumerate().rev() {
        let dir = &block.args[0];
        let out = regenerate(block, k);
        let want = as_shown(&fs::read_to_string(out.join("report.md")).unwrap());
        let pics = pictures(&readme, dir);
        if update {
            updated.replace_range(block.body.clone(), &want);
            copy_report(&out, &root().join(dir).join("report"), &pics);
        } else {
            assert_eq!(
                readme[block.body.clone()],
                want,
                "the README's report of {dir} is not what `isa report {}` says today: \
                 UPDATE_README=1 cargo test -p host-trainer --test readme",
                block.args.join(" ")
            );
            for p in &pics {
                let shown = root().join(dir).join("report").join(p);
                let drawn = fs::read(out.join(p)).unwrap_or_else(|e| panic!("{p}: {e}"));
                assert!(
                    fs::read(&shown).is_ok_and(|b| b == drawn),
                    "{} is not the picture `isa report {dir}` draws today: \
                     UPDATE_README=1 cargo test -p host-trainer --test readme",
                    shown.display()
                );
            }
        }
        fs::remove_dir_all(&out).ok();
    }
    if update && updated != readme {
        fs::write(&path, updated).unwrap();
    }
}

#[test]
fn report_blocks_are_found_and_their_pictures_named() {
    let text = "intro\n<!-- isa report results/a --reps 100 -->\nold\n<!-- end of isa report -->\n\
                ![x](results/a/report/t.png) ![y](results/b/report/u.png)\n\
                <!-- isa report results/b -->\n<!-- end of isa report -->\n";
    let b = blocks(text).unwrap();
    assert_eq!(b.len(), 2);
    assert_eq!(b[0].args, ["results/a", "--reps", "100"]);
    assert_eq!(&text[b[0].body.clone()], "\nold\n");
    assert_eq!(b[1].args, ["results/b"]);
    assert_eq!(pictures(text, "results/a"), ["t.png"]);
    assert_eq!(pictures(text, "results/b"), ["u.png"]);
    assert!(blocks("<!-- isa report results/a -->\nno end")
        .unwrap_err()
        .contains("has no `<!-- end of isa report -->`"));
    assert_eq!(as_shown("## t\n\n| a |\n"), "\n\n#### t\n\n| a |\n\n");
}
