//! `reloc-pdr demo`: the whole pipeline on a built-in scenario, as a user would run it:
//! `simulate` -> `build-map --tags` (the map in the surveyed frame, metric scale) -> `run --map
//! --method all` (PDR, DW-PDR/vision and Ours from the same fixes) -> `eval` against the marker
//! points (which the walker passes on foot: `--phone-ahead` the world's holding distance) and
//! against the full ground-truth trajectory (the phone's). Each stage is the subcommand itself
//! (same checks, same progress bars); the demo adds the report folder: `README.md` (the
//! paper-style tables, the run's counts and where the time went), `metrics.json` (labels `PDR`,
//! `DW-PDR/vision`, `Ours`), and the evaluations' tables and plots in `eval-markers/` and
//! `eval-groundtruth/`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::flag_values;
use anyhow::{bail, Context, Result};
use clap::{Args as ClapArgs, FromArgMatches};
use serde_json::{json, Value};

/// Built-in scenarios of the demo.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DemoScenario {
    /// The paper's Table I setting: an indoor corridor.
    Corridor,
    /// Table II: outdoors, overcast.
    Overcast,
    /// Table III: outdoors at night.
    Night,
    /// A 30 m walk for quick checks (not a paper table).
    Tiny,
}

impl DemoScenario {
    fn name(self) -> &'static str {
        match self {
            DemoScenario::Corridor => "corridor",
            DemoScenario::Overcast => "overcast",
            DemoScenario::Night => "night",
            DemoScenario::Tiny => "tiny",
        }
    }
}

/// Arguments of `reloc-pdr demo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario to run.
    #[arg(long, value_enum, default_value_t = DemoScenario::Corridor, conflicts_with = "all_scenarios")]
    pub scenario: DemoScenario,
    /// Run corridor, overcast and night, one sub-folder each, and one README with the three tables.
    #[arg(long)]
    pub all_scenarios: bool,
    /// Random seed of the scenario.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Report folder (created; a scenario and map already in it from the same seed are reused).
    #[arg(long)]
    pub out: PathBuf,
    /// Relocalization worker threads.
    #[arg(
        long,
        value_parser = flag_values::at_least_one,
        allow_negative_numbers = true,
        default_value_t = 2
    )]
    pub threads: usize,
    /// Relocalize without the position prior (the paper's retrieval over the whole map). By
    /// default each photo goes with the fused estimate as a prior (`run --map --prior`): fewer
    /// wrong places, higher recall and lower latency on corridor, overcast and night.
    #[arg(long)]
    pub no_prior: bool,
    /// Image size WIDTHxHEIGHT of the scenario (default: the world's camera).
    #[arg(long, value_parser = flag_values::image_size)]
    pub size: Option<(u32, u32)>,
    /// Use this finished `simulate` output of the same scenario and seed instead of simulating
    /// (one scenario only).
    #[arg(long, conflicts_with = "all_scenarios")]
    pub scenario_dir: Option<PathBuf>,
    /// Use this map of the scenario (built by `build-map --tags`) instead of building one (one
    /// scenario only; needs --scenario-dir).
    #[arg(long, requires = "scenario_dir")]
    pub map: Option<PathBuf>,
    /// The local-feature ONNX model for build-map and run (default: .deps/models/xfeat.onnx);
    /// a reused map must have been built with the same model.
    #[arg(long, value_name = "PATH")]
    pub feature_model: Option<PathBuf>,
}

/// The labels of the report, in table order, with the `run --method all` file of each.
fn estimates(ours_file: &str) -> [(&'static str, String); 3] {
    [
        ("PDR", "pdr.csv".to_owned()),
        ("DW-PDR/vision", "dw.csv".to_owned()),
        ("Ours", ours_file.to_owned()),
    ]
}

/// Parses the arguments of a subcommand from a list, as the command line would.
fn parse<A: ClapArgs + FromArgMatches>(name: &'static str, argv: &[String]) -> Result<A> {
    let cmd = A::augment_args(clap::Command::new(name).no_binary_name(true));
    let m = cmd
        .try_get_matches_from(argv)
        .with_context(|| format!("demo: bad {name} arguments {argv:?}"))?;
    Ok(A::from_arg_matches(&m)?)
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// One timed stage.
struct Timer {
    stages: Vec<(String, f64)>,
    n: usize,
    total: usize,
}

impl Timer {
    fn run<T>(&mut self, what: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
        self.n += 1;
        eprintln!("[demo {}/{}] {what}", self.n, self.total);
        let start = Instant::now();
        let out = f()?;
        let secs = start.elapsed().as_secs_f64();
        eprintln!("[demo {}/{}] {what}: {secs:.1} s", self.n, self.total);
        self.stages.push((what.to_owned(), secs));
        Ok(out)
    }
}

/// Runs the subcommand.
pub fn execute(args: Args) -> Result<()> {
    check_given_inputs(&args)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let scenarios = if args.all_scenarios {
        vec![
            DemoScenario::Corridor,
            DemoScenario::Overcast,
            DemoScenario::Night,
        ]
    } else {
        vec![args.scenario]
    };
    let mut sections = Vec::new();
    let mut all_metrics = serde_json::Map::new();
    for sc in &scenarios {
        let dir = if args.all_scenarios {
            args.out.join(sc.name())
        } else {
            args.out.clone()
        };
        let (section, metrics) = run_one(&args, *sc, &dir)?;
        sections.push(section);
        all_metrics.insert(sc.name().to_owned(), metrics);
    }
    if args.all_scenarios {
        let text = format!(
            "# ReLoc-PDR demo: all scenarios (seed {})\n\n{}",
            args.seed,
            sections.join("\n")
        );
        write_text(&args.out.join("README.md"), &text)?;
        write_text(
            &args.out.join("metrics.json"),
            &serde_json::to_string_pretty(&Value::Object(all_metrics))?,
        )?;
    }
    eprintln!("[demo] report: {}", args.out.join("README.md").display());
    Ok(())
}

/// Fails, before the report folder is created, when --scenario-dir is not a finished scenario
/// of --scenario and --seed, or --map is no file.
fn check_given_inputs(args: &Args) -> Result<()> {
    if let Some(d) = &args.scenario_dir {
        if !scenario_done(d, args.scenario.name(), args.seed) {
            bail!(
                "--scenario-dir {}: not a finished `{}` scenario of seed {}",
                d.display(),
                args.scenario.name(),
                args.seed
            );
        }
    }
    if let Some(m) = &args.map {
        if !m.is_file() {
            bail!("--map {}: no such file", m.display());
        }
    }
    Ok(())
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    reloc_pdr_core::io::write_atomic(path, |w| {
        use std::io::Write;
        w.write_all(text.as_bytes())
            .map_err(|e| reloc_pdr_core::Error::io(path, e))
    })
    .with_context(|| format!("cannot write {}", path.display()))
}

/// Whether `dir` holds a finished scenario of `name` and `seed`.
fn scenario_done(dir: &Path, name: &str, seed: u64) -> bool {
    let Ok(text) = std::fs::read_to_string(dir.join("scenario.json")) else {
        return false;
    };
    let Ok(v) = serde_json::from_str::<Value>(&text) else {
        return false;
    };
    v["name"] == name && v["seed"] == seed && dir.join("query/images.csv").is_file()
}

/// One scenario into `dir`; returns its README section and metrics.
fn run_one(args: &Args, sc: DemoScenario, dir: &Path) -> Result<(String, Value)> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let given_scenario = args.scenario_dir.clone();
    let scenario = given_scenario.unwrap_or_else(|| dir.join("scenario"));
    let map = args.map.clone().unwrap_or_else(|| dir.join("map.db"));
    let run_dir = dir.join("run");
    let mut timer = Timer {
        stages: Vec::new(),
        n: 0,
        total: 5,
    };
    let reuse_scenario = scenario_done(&scenario, sc.name(), args.seed);
    timer.run(
        &format!("simulate {} (seed {})", sc.name(), args.seed),
        || {
            if reuse_scenario {
                eprintln!("  reusing {}", scenario.display());
                return Ok(());
            }
            let mut argv = vec![
                "--scenario".into(),
                sc.name().into(),
                "--seed".into(),
                args.seed.to_string(),
                "--out".into(),
                s(&scenario),
                "--force".into(),
            ];
            if let Some((w, h)) = args.size {
                argv.extend(["--size".into(), format!("{w}x{h}")]);
            }
            super::simulate::execute(parse("simulate", &argv)?)
        },
    )?;
    let reuse_map = (reuse_scenario && map.is_file()) || args.map.is_some();
    timer.run("build-map --tags", || {
        if reuse_map {
            eprintln!("  reusing {}", map.display());
            return Ok(());
        }
        let _ = std::fs::remove_file(&map);
        let mut argv = vec![
            "--colmap".into(),
            s(&scenario.join("mapping/colmap")),
            "--images".into(),
            s(&scenario.join("mapping/images")),
            "--tags".into(),
            s(&scenario.join("world/tags.csv")),
            "--out".into(),
            s(&map),
        ];
        if let Some(m) = &args.feature_model {
            argv.extend(["--feature-model".into(), s(m)]);
        }
        super::build_map::execute(parse("build-map", &argv)?)
    })?;
    let summary_path = run_dir.join("summary.json");
    timer.run("run --map --method all", || {
        let mut argv = vec![
            "--imu".into(),
            s(&scenario.join("query/imu.csv")),
            "--map".into(),
            s(&map),
            "--images".into(),
            s(&scenario.join("query/images.csv")),
            "--method".into(),
            "all".into(),
            "--out".into(),
            s(&run_dir),
            "--observations-out".into(),
            s(&run_dir.join("observations.csv")),
            "--photo-log".into(),
            s(&run_dir.join("photos.csv")),
            "--summary-json".into(),
            s(&summary_path),
            "--threads".into(),
            args.threads.to_string(),
        ];
        if !args.no_prior {
            argv.push("--prior".into());
        }
        if let Some(m) = &args.feature_model {
            argv.extend(["--feature-model".into(), s(m)]);
        }
        std::fs::create_dir_all(&run_dir)
            .with_context(|| format!("cannot create {}", run_dir.display()))?;
        super::run::execute(parse("run", &argv)?)
    })?;
    let ours_model = reloc_pdr_core::fusion::FusionConfig::default().model;
    let ours_file = format!("{}.csv", super::run::ours_method(ours_model).label());
    let est = estimates(&ours_file);
    // The markers are passed on foot, the truth is the phone's: the phone held ahead of the
    // walker is moved back onto the walker for the markers only.
    let phone_ahead = reloc_pdr_eval::synthetic::world::WorldDescription::builtin(sc.name())?
        .walk
        .hold
        .forward_m;
    let mut evals = Vec::new();
    for (what, reference, folder, ahead) in [
        (
            "markers",
            scenario.join("query/markers.csv"),
            "eval-markers",
            phone_ahead,
        ),
        (
            "ground truth",
            scenario.join("query/groundtruth.tum"),
            "eval-groundtruth",
            0.0,
        ),
    ] {
        let out = dir.join(folder);
        timer.run(&format!("eval against the {what}"), || {
            let mut argv = vec!["--reference".into(), s(&reference)];
            for (label, file) in &est {
                argv.extend([
                    "--estimate".into(),
                    s(&run_dir.join(file)),
                    "--label".into(),
                    (*label).to_owned(),
                ]);
            }
            argv.extend([
                "--phone-ahead".into(),
                ahead.to_string(),
                "--out".into(),
                s(&out),
            ]);
            super::eval::execute(parse("eval", &argv)?)
        })?;
        evals.push((what, folder, out));
    }
    report(
        args,
        sc,
        dir,
        &scenario,
        &timer.stages,
        &summary_path,
        &evals,
        &ours_file,
    )
}

fn read_json(path: &Path) -> Result<Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))
}

/// Writes `README.md` and `metrics.json` of one scenario; returns the README and metrics.
#[allow(clippy::too_many_arguments)]
fn report(
    args: &Args,
    sc: DemoScenario,
    dir: &Path,
    scenario: &Path,
    stages: &[(String, f64)],
    summary_path: &Path,
    evals: &[(&str, &str, PathBuf)],
    ours_file: &str,
) -> Result<(String, Value)> {
    let summary = read_json(summary_path)?;
    let scenario_json = read_json(&scenario.join("scenario.json"))?;
    let live = &summary["live"];
    let mut md = format!(
        "## {} (seed {})\n\nWalk: {:.1} m in {:.1} s, {} steps, {} photos in the stream. \
         Map: {} mapping images. Ours = `{}` (the default fusion model). Relocalization {}.\n\n",
        sc.name(),
        args.seed,
        scenario_json["walk_length_m"].as_f64().unwrap_or(f64::NAN),
        scenario_json["walk_duration_s"]
            .as_f64()
            .unwrap_or(f64::NAN),
        live["steps"],
        live["photos"],
        scenario_json["mapping_images"],
        ours_file.trim_end_matches(".csv"),
        if args.no_prior {
            "over the whole map (`--no-prior`, the paper's retrieval)"
        } else {
            "with the fused estimate as a position prior (`run --map --prior`)"
        },
    );
    let mut metrics = serde_json::Map::new();
    for (what, folder, out) in evals {
        let table = std::fs::read_to_string(out.join("table.md"))
            .with_context(|| format!("cannot read {}", out.join("table.md").display()))?;
        md.push_str(&format!(
            "### Against the {what} (`{folder}/`, plots there)\n\n{table}\n"
        ));
        let m = read_json(&out.join("metrics.json"))?;
        let rows: Vec<Value> = m["estimates"]
            .as_array()
            .map(|a| {
                a.iter()
                    .map(|e| {
                        json!({"label": e["label"], "rmse": e["rmse"], "max": e["max"],
                               "loop_error": e["loop_error"], "n": e["n"]})
                    })
                    .collect()
            })
            .unwrap_or_default();
        metrics.insert((*what).replace(' ', "_"), Value::Array(rows));
    }
    let fusion = &summary["fusion"]["fixes"];
    let ours_label = ours_file.trim_end_matches(".csv");
    let ours = summary["methods"]
        .as_array()
        .and_then(|a| a.iter().find(|m| m["method"] == ours_label))
        .cloned()
        .unwrap_or(Value::Null);
    md.push_str(&format!(
        "### The run\n\n- photos sent {} (one per step within the tolerance), localized {}; fixes \
         below the inlier gate {}, attached {}; Ours: {} accepted, {} gated out, {} at zero \
         weight, {} re-acquisitions\n- relocalization latency median {:.0} ms, p90 {:.0} ms on {} \
         worker(s); real-time factor of the run {:.2} (walk {:.1} s / wall {:.1} s)\n\n",
        live["jobs"],
        live["localized"],
        fusion["unreliable"],
        fusion["attached"],
        ours["fixes_used"],
        ours["fixes_gated"],
        ours["fixes_zero_weight"],
        ours["reacquisitions"],
        live["latency_ms"]["median"].as_f64().unwrap_or(f64::NAN),
        live["latency_ms"]["p90"].as_f64().unwrap_or(f64::NAN),
        live["workers"],
        live["realtime_factor"].as_f64().unwrap_or(f64::NAN),
        live["walk_s"].as_f64().unwrap_or(f64::NAN),
        live["wall_s"].as_f64().unwrap_or(f64::NAN),
    ));
    md.push_str("### Where the time went\n\n| stage | seconds |\n|---|---:|\n");
    let total: f64 = stages.iter().map(|(_, t)| t).sum();
    for (name, t) in stages {
        md.push_str(&format!("| {name} | {t:.1} |\n"));
    }
    md.push_str(&format!("| total | {total:.1} |\n\n"));
    md.push_str(
        "Files: `scenario/` (simulate, or `--scenario-dir`), `map.db` (build-map, or `--map`), `run/` (trajectories `pdr.csv`, \
         `dw.csv`, `ours-*.csv`, every fix in `observations.csv`, one row per photo in \
         `photos.csv`, `summary.json`).\n",
    );
    let metrics = json!({
        "scenario": sc.name(),
        "seed": args.seed,
        "ours_method": ours_label,
        "prior": !args.no_prior,
        "labels": ["PDR", "DW-PDR/vision", "Ours"],
        "evaluations": Value::Object(metrics),
        "run": summary,
        "stages_s": stages.iter().map(|(n, t)| json!({"stage": n, "seconds": t})).collect::<Vec<_>>(),
    });
    write_text(&dir.join("README.md"), &format!("# ReLoc-PDR demo\n\n{md}"))?;
    write_text(
        &dir.join("metrics.json"),
        &serde_json::to_string_pretty(&metrics)?,
    )?;
    Ok((md, metrics))
}
