//! `reloc-pdr eval-loc`: recall of a localization results file against ground truth
//! (`reloc_pdr_eval::localization`) at (0.25 m, 2°), (0.5 m, 5°), (5 m, 10°), and the
//! wrong-place count (localized more than 5 m off).

use std::collections::{HashMap, HashSet};
use std::path::PathBuf;

use anyhow::bail;

use reloc_pdr_core::relocalization::read_results;
use reloc_pdr_eval::localization::{
    colmap_truth, map_to_world, names_without_truth, pose_errors, recall, simulation_truth,
    WRONG_PLACE_M,
};
use reloc_pdr_maps::store::Map;

/// Arguments of `reloc-pdr eval-loc`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Results file of `localize` (hloc format).
    #[arg(long)]
    results: PathBuf,
    /// A simulated scenario folder: truth from `query/groundtruth.tum`, `query/images.csv`,
    /// `query/camera.json` and `scenario.json`.
    #[arg(long, conflicts_with = "colmap")]
    scenario: Option<PathBuf>,
    /// A COLMAP model whose image poses are the truth (names as in the results).
    #[arg(long)]
    colmap: Option<PathBuf>,
    /// The map: with --colmap, the model is moved into the map frame by its world_from_colmap;
    /// with --scenario and --align-map, its database cameras give the map-to-world fit.
    #[arg(long)]
    map: Option<PathBuf>,
    /// With --scenario: fit map frame -> world on the map's database cameras against
    /// `mapping/groundtruth.tum` (for maps whose tag frame is off); needs --map.
    #[arg(long)]
    align_map: bool,
    /// Print the errors of every query.
    #[arg(long)]
    per_query: bool,
    /// Also write the report as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Runs the command.
pub fn execute(args: Args) -> anyhow::Result<()> {
    if args.align_map && args.scenario.is_none() {
        bail!("--align-map needs --scenario (a COLMAP truth is moved by the map's own frame)");
    }
    if args.scenario.is_some() && args.map.is_some() && !args.align_map {
        bail!(
            "with --scenario, --map serves --align-map only (the truth is in the world frame): \
             add --align-map, or leave --map out"
        );
    }
    let results = read_results(&args.results)?;
    let map = args.map.as_deref().map(Map::open).transpose()?;
    let (truth, align) = match (&args.scenario, &args.colmap) {
        (Some(dir), None) => {
            let truth = simulation_truth(
                &dir.join("query/images.csv"),
                &dir.join("query/groundtruth.tum"),
                &dir.join("scenario.json"),
                None,
            )?;
            let align = if args.align_map {
                let Some(map) = &map else {
                    bail!("--align-map needs --map");
                };
                let centres: Vec<_> = map
                    .images()?
                    .into_iter()
                    .map(|im| (im.name, im.cam_from_world))
                    .collect();
                let s = map_to_world(&centres, &dir.join("mapping/groundtruth.tum"))?;
                println!(
                    "map -> world fit on the database cameras: scale {:.4}, yaw {:.2} deg",
                    s.scale,
                    s.yaw_deg()
                );
                Some(s)
            } else {
                None
            };
            (truth, align)
        }
        (None, Some(dir)) => {
            let wfc = map.as_ref().map(|m| m.meta().world_from_colmap);
            (colmap_truth(dir, wfc.as_ref())?, None)
        }
        _ => bail!("give --scenario DIR or --colmap MODEL"),
    };
    let missing = names_without_truth(&results, &truth);
    let example = truth.keys().min().map_or("none", String::as_str);
    check_names(&args, results.len(), &missing, example)?;
    // Every query with truth counts, localized or not. The results file only has the
    // localized ones, so the denominator is the queries `localize` was given (its log beside
    // the results) that have truth; without a log, every photo of a scenario, or the results
    // of a COLMAP model that have truth.
    let log = args.results.with_file_name(format!(
        "{}_log.csv",
        args.results
            .file_stem()
            .map_or_else(|| "poses".into(), |s| s.to_string_lossy().into_owned())
    ));
    let n = count_log_queries(&log, &truth).unwrap_or(if args.scenario.is_some() {
        truth.len()
    } else {
        results.len() - missing.len()
    });
    let errors = pose_errors(&results, &truth, align.as_ref());
    let report = recall(errors, n);
    let unitless = args.colmap.is_some() && !map.as_ref().is_some_and(|m| m.meta().scale_known);
    let unit = if unitless { "units" } else { "m" };
    println!(
        "{}: {} of {} queries localized; median error {}",
        args.results.display(),
        report.localized,
        report.queries,
        if report.localized == 0 {
            "n/a".to_string()
        } else {
            format!(
                "{:.3} {unit}, {:.2} deg",
                report.median_position_m, report.median_rotation_deg
            )
        }
    );
    if unitless {
        println!(
            "  errors in the COLMAP model's units, not metres (no map with a metric scale given); \
             the recall thresholds below are in those units too"
        );
    }
    for (m, d, f) in &report.recall {
        println!("  recall ({m} {unit}, {d} deg): {:.1} %", 100.0 * f);
    }
    println!(
        "  wrong place (> {WRONG_PLACE_M} {unit}): {} ({:.1} % of queries)",
        report.wrong_place,
        100.0 * report.wrong_place as f64 / report.queries.max(1) as f64
    );
    if args.per_query {
        for e in &report.errors {
            println!(
                "  {} {:.3} {unit} {:.2} deg",
                e.name, e.position_m, e.rotation_deg
            );
        }
    }
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        reloc_pdr_core::io::write_atomic(p, |w| {
            use std::io::Write;
            w.write_all(text.as_bytes())
                .map_err(|e| reloc_pdr_core::Error::io(p, e))
        })?;
    }
    Ok(())
}

/// Results are matched to the truth by name. Of `results` results, `missing` name no truth
/// (`example` is a name of the truth): when none has truth (names relative to another folder,
/// the wrong scenario) it is an error, when some have none a warning.
fn check_names(args: &Args, results: usize, missing: &[&str], example: &str) -> anyhow::Result<()> {
    let Some(first) = missing.first() else {
        return Ok(());
    };
    let (source, hint) = match (&args.scenario, &args.colmap) {
        (Some(dir), _) => (
            dir.join("query/images.csv"),
            "`localize --images` with the scenario's images.csv, not its folder",
        ),
        (_, dir) => (
            dir.clone().unwrap_or_default(),
            "the model's image names: `localize --images LIST --image-root` its image folder",
        ),
    };
    if missing.len() == results {
        bail!(
            "{}: none of its {} image names has ground truth in {} (results name `{first}`, \
             the truth e.g. `{example}`): names must be spelt as in the truth, relative to the \
             same folder ({hint})",
            args.results.display(),
            results,
            source.display()
        );
    }
    tracing::warn!(
        "{}: {} of {} results have no ground truth in {} and are not counted (first: `{first}`)",
        args.results.display(),
        missing.len(),
        results,
        source.display()
    );
    Ok(())
}

/// The queries of a `localize` log (its rows) that have truth, when the log exists; the log
/// writes a `,` of a name as `_`.
fn count_log_queries<T>(path: &std::path::Path, truth: &HashMap<String, T>) -> Option<usize> {
    let text = std::fs::read_to_string(path).ok()?;
    let names: HashSet<String> = truth.keys().map(|n| n.replace(',', "_")).collect();
    Some(
        text.lines()
            .skip(1)
            .filter_map(|l| l.split(',').next())
            .filter(|name| names.contains(*name))
            .count(),
    )
}
