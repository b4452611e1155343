//! `timeless-exp reproduce [--quick]`: regenerates every committed figure and table under
//! docs/figures, each by the `timeless-exp` command the docs name for it, and records beside it
//! the command, the commit and how long it took (`reproduced.json`).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use serde::Serialize;
use timeless_node::UsageError;

/// One committed output folder and the commands that write it.
#[derive(Debug)]
pub struct Recipe {
    /// The folder under docs/figures.
    pub folder: &'static str,
    /// The `timeless-exp` arguments both forms share (without `--out`).
    pub args: &'static str,
    /// What the committed run added to them.
    pub full: &'static str,
    /// What the reduced form adds instead, so it writes the same files in seconds.
    pub quick: &'static str,
}

/// The reduction most recipes use: one seed, two episodes.
const SMALL: &str = "--seeds 1 --episodes 2";

impl Recipe {
    const fn new(folder: &'static str, args: &'static str) -> Self {
        Self { folder, args, full: "", quick: SMALL }
    }
    const fn full(self, full: &'static str) -> Self {
        Self { full, ..self }
    }
    const fn quick(self, quick: &'static str) -> Self {
        Self { quick, ..self }
    }
    /// The whole argument list of one form.
    pub fn command(&self, quick: bool) -> String {
        let extra = if quick { self.quick } else { self.full };
        if extra.is_empty() {
            self.args.to_string()
        } else {
            format!("{} {extra}", self.args)
        }
    }
}

/// The MuJoCo plant the README's test command installs; the MuJoCo recipe runs it.
const MUJOCO_PLANT: &str = ".venv/bin/timeless-plant-mujoco";

/// Every committed output, in the order they run (the docs link to each by its folder).
pub const RECIPES: &[Recipe] = &[
    Recipe::new("exp1", "exp1"),
    Recipe::new("exp2", "exp2"),
    Recipe::new("exp2-quick-fair", "exp2 --quick"),
    Recipe::new("exp2-adam-quick", "exp2 --quick --fit adam"),
    Recipe::new("exp2-dt-ridge-1e-3", "exp2 --methods dt --ridge-lambda 1e-3"),
    Recipe::new("exp2-horizon-observed", "exp2 --methods dt,dt-euler --dt-horizon observed"),
    Recipe::new("exp2-exponential", "exp2 --intervals exponential"),
    Recipe::new("exp2-obs-noise-0.1", "exp2 --obs-noise 0.1"),
    Recipe::new("exp2-derivatives-fd", "exp2 --derivatives fd --methods ct,dt-euler,ce"),
    Recipe::new("exp2-derivatives-none", "exp2 --methods ct --derivatives none").full("--seeds 3"),
    Recipe::new("exp2-tv-linear", "exp2 --methods ct --policy tv-linear:11"),
    Recipe::new("exp2-mlp-t-quick", "exp2 --quick --methods ct --policy mlp-t:16"),
    Recipe::new("exp2-stack-quick", "exp2 --stack --quick").quick("--methods ct --seeds 1 --episodes 2"),
    Recipe::new("exp3", "exp3"),
    Recipe::new("exp3/stack-goal", "exp3 --stack --latencies lognormal:0.005,0.5"),
    Recipe::new("plants/rust", "plants").quick("--seeds 1 --episodes 2 --models affine"),
    Recipe::new("plants/rust-stack", "plants --stack --models affine"),
    Recipe::new(
        "plants/mujoco-stack",
        "plants --stack --models affine --plant-command .venv/bin/timeless-plant-mujoco",
    )
    .quick("--methods ct --seeds 1 --episodes 2"),
    Recipe::new("swingup", "swingup")
        .quick("--seeds 1 --episodes 2 --errs 2 --reference-seeds 1 --reference-episodes 2 --methods ct,ce"),
    Recipe::new("swingup-cartpole", "swingup --task cartpole --errs 2 --methods ct")
        .full("--episodes 40 --policy-steps 300 --reference-seeds 1 --reference-episodes 30")
        .quick("--seeds 1 --episodes 2 --reference-seeds 1 --reference-episodes 1"),
    Recipe::new("swingup-stack", "swingup --stack --methods ct --errs 2")
        .quick("--seeds 1 --episodes 2 --reference-seeds 1 --reference-episodes 1"),
    Recipe::new("fleet", "fleet").quick("--n 8 --single-episodes 2 --fleet-episodes 1"),
];

/// Flags of `reproduce`.
#[derive(Debug, Args)]
pub struct ReproduceArgs {
    /// The reduced form of every recipe (1 seed, 2 episodes; minutes in all): it writes the same
    /// files, not the committed numbers.
    #[arg(long)]
    quick: bool,
    /// Where to write the folders (the committed ones are under docs/figures).
    #[arg(long, default_value = "docs/figures")]
    out: PathBuf,
    /// Only these folders, comma separated (see --list).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Print every folder with its command and exit.
    #[arg(long)]
    list: bool,
    /// Recipes run at once, each printing its output when it ends (default 1, live output; 2
    /// with --quick, whose timings are not results: the full form's tables quote seconds).
    #[arg(long)]
    jobs: Option<usize>,
}

/// What `reproduced.json` records beside each regenerated folder.
#[derive(Debug, Serialize)]
struct Provenance<'a> {
    command: String,
    commit: String,
    quick: bool,
    seconds: f64,
    folder: &'a str,
}

/// Runs `timeless-exp reproduce`.
pub fn run(args: &ReproduceArgs) -> Result<()> {
    let recipes = selected(&args.only)?;
    if args.list {
        for r in &recipes {
            println!(
                "{:<24} timeless-exp {} --out {}",
                r.folder,
                r.command(args.quick),
                args.out.join(r.folder).display()
            );
        }
        return Ok(());
    }
    if recipes.iter().any(|r| r.command(args.quick).contains(MUJOCO_PLANT)) && !Path::new(MUJOCO_PLANT).exists() {
        return Err(UsageError::new(
            "only",
            format!("plants/mujoco-stack runs {MUJOCO_PLANT}: install it with the README's test command (pip install ./nodes/plant-mujoco) or leave the folder out with --only"),
        )
        .into());
    }
    let jobs = args.jobs.unwrap_or(if args.quick { 2 } else { 1 });
    if jobs == 0 {
        return Err(UsageError::new("jobs", "must be at least 1").into());
    }
    let exe = std::env::current_exe().context("finding timeless-exp")?;
    let commit = commit();
    let started = Instant::now();
    let next = AtomicUsize::new(0);
    let failed = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(recipes.len()) {
            scope.spawn(|| {
                while let Some(recipe) = recipes.get(next.fetch_add(1, Ordering::SeqCst)) {
                    if let Err(e) = reproduce_one(&exe, recipe, args, &commit, jobs > 1) {
                        failed.lock().unwrap_or_else(|e| e.into_inner()).push(format!("{e:#}"));
                    }
                }
            });
        }
    });
    let failed = failed.into_inner().unwrap_or_else(|e| e.into_inner());
    if !failed.is_empty() {
        bail!("{}", failed.join("\n"));
    }
    eprintln!(
        "reproduced {} folders under {} in {:.0} s",
        recipes.len(),
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Runs one recipe and writes its `reproduced.json`; `captured`: its output is printed when it
/// ends (another recipe runs beside it), else it goes straight to the terminal.
fn reproduce_one(exe: &Path, recipe: &Recipe, args: &ReproduceArgs, commit: &str, captured: bool) -> Result<()> {
    let command = recipe.command(args.quick);
    let out = args.out.join(recipe.folder);
    let index = RECIPES.iter().position(|r| r.folder == recipe.folder).unwrap_or(0) + 1;
    let tag = format!("[{index}/{}] {}", RECIPES.len(), recipe.folder);
    eprintln!("{tag}: timeless-exp {command} --out {}", out.display());
    let start = Instant::now();
    let mut child = Command::new(exe);
    child.args(command.split_whitespace()).arg("--out").arg(&out);
    let status = if captured {
        let output = child.output().with_context(|| format!("running timeless-exp {command}"))?;
        eprint!("{}{}", String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
        output.status
    } else {
        child.status().with_context(|| format!("running timeless-exp {command}"))?
    };
    if !status.success() {
        bail!("{}: timeless-exp {command} failed ({status})", recipe.folder);
    }
    let provenance = Provenance {
        command: format!("timeless-exp {command} --out {}", out.display()),
        commit: commit.to_string(),
        quick: args.quick,
        seconds: start.elapsed().as_secs_f64(),
        folder: recipe.folder,
    };
    let path = out.join("reproduced.json");
    std::fs::write(&path, serde_json::to_string_pretty(&provenance)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    eprintln!("{tag} done in {:.0} s", provenance.seconds);
    Ok(())
}

/// The recipes `--only` names (all when empty); an unknown folder is a usage error naming it.
fn selected(only: &[String]) -> Result<Vec<&'static Recipe>> {
    if only.is_empty() {
        return Ok(RECIPES.iter().collect());
    }
    only.iter()
        .map(|name| {
            RECIPES.iter().find(|r| r.folder == name).ok_or_else(|| {
                let known: Vec<&str> = RECIPES.iter().map(|r| r.folder).collect();
                UsageError::new("only", format!("{name} is not a reproduced folder (one of {})", known.join(", ")))
                    .into()
            })
        })
        .collect()
}

/// The commit the outputs come from (`git describe --always --dirty`), or "unknown" outside git.
fn commit() -> String {
    Command::new("git")
        .args(["describe", "--always", "--dirty", "--abbrev=12"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[test]
    fn every_recipe_parses_in_both_forms() {
        for recipe in RECIPES {
            for form in [recipe.command(false), recipe.command(true)] {
                let argv = std::iter::once("timeless-exp").chain(form.split_whitespace()).chain(["--out", "x"]);
                crate::cli::Cli::try_parse_from(argv).unwrap_or_else(|e| panic!("{}: {form}: {e}", recipe.folder));
            }
        }
    }

    #[test]
    fn an_unknown_folder_is_named() {
        let err = selected(&["exp9".into()]).unwrap_err().to_string();
        assert!(err.contains("exp9") && err.contains("exp2-stack-quick"), "{err}");
    }
}
