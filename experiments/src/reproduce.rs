//! `timeless-exp reproduce [--quick]`: regenerates every committed figure and table under
//! docs/figures, each by the `timeless-exp` command the docs name for it, and records beside it
//! the command, the commit and how long it took (`reproduced.json`).

use std::path::{Path, PathBuf};
use std::process::Command;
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
    /// The `timeless-exp` arguments of the committed run (without `--out`).
    pub full: &'static str,
    /// A reduced form that writes the same files in seconds (fewer seeds and episodes).
    pub quick: &'static str,
}

/// The MuJoCo plant the README's test command installs; the MuJoCo recipe runs it.
const MUJOCO_PLANT: &str = ".venv/bin/timeless-plant-mujoco";

/// Every committed output, in the order they run (the docs link to each by its folder).
pub const RECIPES: &[Recipe] = &[
    Recipe { folder: "exp1", full: "exp1", quick: "exp1 --quick --seeds 1 --episodes 2" },
    Recipe { folder: "exp2", full: "exp2", quick: "exp2 --quick --seeds 1 --episodes 2" },
    Recipe { folder: "exp2-quick-fair", full: "exp2 --quick", quick: "exp2 --quick --seeds 1 --episodes 2" },
    Recipe {
        folder: "exp2-adam-quick",
        full: "exp2 --quick --fit adam",
        quick: "exp2 --quick --fit adam --seeds 1 --episodes 2",
    },
    Recipe {
        folder: "exp2-dt-ridge-1e-3",
        full: "exp2 --methods dt --ridge-lambda 1e-3",
        quick: "exp2 --methods dt --ridge-lambda 1e-3 --quick --seeds 1 --episodes 2",
    },
    Recipe {
        folder: "exp2-horizon-observed",
        full: "exp2 --methods dt,dt-euler --dt-horizon observed",
        quick: "exp2 --methods dt,dt-euler --dt-horizon observed --quick --seeds 1 --episodes 2",
    },
    Recipe {
        folder: "exp2-exponential",
        full: "exp2 --intervals exponential",
        quick: "exp2 --intervals exponential --quick --seeds 1 --episodes 2",
    },
    Recipe {
        folder: "exp2-obs-noise-0.1",
        full: "exp2 --obs-noise 0.1",
        quick: "exp2 --obs-noise 0.1 --quick --seeds 1 --episodes 2",
    },
    Recipe {
        folder: "exp2-derivatives-fd",
        full: "exp2 --derivatives fd --methods ct,dt-euler,ce",
        quick: "exp2 --derivatives fd --methods ct,dt-euler,ce --quick --seeds 1 --episodes 2",
    },
    Recipe {
        folder: "exp2-derivatives-none",
        full: "exp2 --seeds 3 --methods ct --derivatives none",
        quick: "exp2 --methods ct --derivatives none --quick --seeds 1 --episodes 2",
    },
    Recipe {
        folder: "exp2-tv-linear",
        full: "exp2 --methods ct --policy tv-linear:11",
        quick: "exp2 --methods ct --policy tv-linear:11 --quick --seeds 1 --episodes 2",
    },
    Recipe {
        folder: "exp2-mlp-t-quick",
        full: "exp2 --quick --methods ct --policy mlp-t:16",
        quick: "exp2 --quick --methods ct --policy mlp-t:16 --seeds 1 --episodes 2",
    },
    Recipe {
        folder: "exp2-stack-quick",
        full: "exp2 --stack --quick",
        quick: "exp2 --stack --quick --methods ct --seeds 1 --episodes 2",
    },
    Recipe { folder: "exp3", full: "exp3", quick: "exp3 --seeds 1 --episodes 2" },
    Recipe {
        folder: "exp3/stack-goal",
        full: "exp3 --stack --latencies lognormal:0.005,0.5",
        quick: "exp3 --stack --latencies lognormal:0.005,0.5 --seeds 1 --episodes 2",
    },
    Recipe { folder: "plants/rust", full: "plants", quick: "plants --seeds 1 --episodes 2 --models affine" },
    Recipe {
        folder: "plants/rust-stack",
        full: "plants --stack --models affine",
        quick: "plants --stack --models affine --seeds 1 --episodes 2",
    },
    Recipe {
        folder: "plants/mujoco-stack",
        full: "plants --stack --models affine --plant-command .venv/bin/timeless-plant-mujoco",
        quick: "plants --stack --models affine --methods ct --seeds 1 --episodes 2 --plant-command .venv/bin/timeless-plant-mujoco",
    },
    Recipe { folder: "fleet", full: "fleet", quick: "fleet --n 8 --single-episodes 2 --fleet-episodes 1" },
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
                command_of(r, args.quick),
                args.out.join(r.folder).display()
            );
        }
        return Ok(());
    }
    if recipes.iter().any(|r| command_of(r, args.quick).contains(MUJOCO_PLANT)) && !Path::new(MUJOCO_PLANT).exists() {
        return Err(UsageError::new(
            "only",
            format!("plants/mujoco-stack runs {MUJOCO_PLANT}: install it with the README's test command (pip install ./nodes/plant-mujoco) or leave the folder out with --only"),
        )
        .into());
    }
    let exe = std::env::current_exe().context("finding timeless-exp")?;
    let commit = commit();
    let started = Instant::now();
    for (i, recipe) in recipes.iter().enumerate() {
        let command = command_of(recipe, args.quick);
        let out = args.out.join(recipe.folder);
        eprintln!("[{}/{}] {}: timeless-exp {command} --out {}", i + 1, recipes.len(), recipe.folder, out.display());
        let start = Instant::now();
        let status = Command::new(&exe)
            .args(command.split_whitespace())
            .arg("--out")
            .arg(&out)
            .status()
            .with_context(|| format!("running timeless-exp {command}"))?;
        if !status.success() {
            bail!("{}: timeless-exp {command} failed ({status})", recipe.folder);
        }
        let provenance = Provenance {
            command: format!("timeless-exp {command} --out {}", out.display()),
            commit: commit.clone(),
            quick: args.quick,
            seconds: start.elapsed().as_secs_f64(),
            folder: recipe.folder,
        };
        let path = out.join("reproduced.json");
        std::fs::write(&path, serde_json::to_string_pretty(&provenance)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("[{}/{}] {} done in {:.0} s", i + 1, recipes.len(), recipe.folder, provenance.seconds);
    }
    eprintln!(
        "reproduced {} folders under {} in {:.0} s",
        recipes.len(),
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn command_of(recipe: &Recipe, quick: bool) -> &'static str {
    if quick {
        recipe.quick
    } else {
        recipe.full
    }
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
            for form in [recipe.full, recipe.quick] {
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
