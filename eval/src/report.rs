//! Reports of an evaluation, laid out like the paper's Tables I-III (rows = estimates, columns
//! RMSE(m), Max Error(m), Loop Error(m), 4 decimals, the best value of each column in bold in
//! Markdown and LaTeX): `metrics.json`, `table.md`, `table.csv`, `table.tex`, and the plotted
//! per-step errors `step_errors.csv`.
//!
//! `metrics.json` is `{"alignment", "reference", "estimates": [{"label", "rmse", "max", "mean",
//! "median", "loop_error", "n", "distance", ...}], ...}` in metres; `loop_error` is `null` when
//! the reference is not a loop (`loop_note` says why). Tools read these keys: keep them.

use std::io::Write;
use std::path::{Path, PathBuf};

use reloc_pdr_core::io::write_atomic;
use serde_json::{json, Value};

use crate::error::{EvalError, Result};
use crate::evaluate::{EstimateResult, Evaluation};

/// Decimals of the table values (the paper's tables use 4).
pub const TABLE_DECIMALS: usize = 4;
/// Column headers of the tables, after the label column.
pub const TABLE_COLUMNS: [&str; 3] = ["RMSE(m)", "Max Error(m)", "Loop Error(m)"];
/// Shown in place of a loop error when the reference is not a loop.
pub const NOT_A_LOOP: &str = "n/a";

fn percent(value: f64, distance: f64) -> Value {
    if distance > 0.0 {
        json!(100.0 * value / distance)
    } else {
        Value::Null
    }
}

fn estimate_json(r: &EstimateResult) -> Value {
    let t = &r.ref_from_est;
    let rows: Vec<Vec<f64>> = (0..3)
        .map(|i| (0..3).map(|j| t.rotation[(i, j)]).collect())
        .collect();
    json!({
        "label": r.label,
        "rmse": r.stats.rmse,
        "max": r.stats.max,
        "mean": r.stats.mean,
        "median": r.stats.median,
        "loop_error": r.loop_error,
        "loop_note": r.loop_note,
        "n": r.stats.n,
        "distance": r.distance,
        "source": r.source.display().to_string(),
        "dropped": r.dropped,
        "rmse_percent_of_distance": percent(r.stats.rmse, r.distance),
        "max_percent_of_distance": percent(r.stats.max, r.distance),
        "loop_error_percent_of_distance": r.loop_error.map_or(Value::Null, |l| percent(l, r.distance)),
        "ref_from_est": {
            "rotation": rows,
            "translation": [t.translation.x, t.translation.y, t.translation.z],
            "scale": t.scale,
            "yaw_deg": t.yaw_deg(),
            "planar": t.planar,
        },
    })
}

/// The `metrics.json` document.
pub fn metrics_json(ev: &Evaluation) -> Value {
    let r = &ev.reference;
    json!({
        "alignment": ev.config.align.name(),
        "alignment_description": ev.config.align.description(),
        "association": ev.config.association.name(),
        "max_time_diff_s": ev.config.max_time_diff_s,
        "end_hold_s": ev.config.end_hold_s,
        "time_offset_s": ev.config.time_offset_s,
        "standstill_s": ev.config.standstill_s,
        "errors": ev.config.errors.name(),
        "reference": {
            "path": r.source.display().to_string(),
            "format": r.format.name(),
            "points": r.points.len(),
            "loop": r.is_loop,
            "end_to_start": r.end_to_start,
            "loop_threshold": crate::reference::LOOP_THRESHOLD_M,
            "notes": r.notes,
        },
        "loop_note": ev.loop_note(),
        "estimates": ev.results.iter().map(estimate_json).collect::<Vec<_>>(),
    })
}

/// The table cells of one estimate: RMSE, max, loop error (`None` when not a loop).
fn row_values(r: &EstimateResult) -> [Option<f64>; 3] {
    [Some(r.stats.rmse), Some(r.stats.max), r.loop_error]
}

/// Formats a table value with [`TABLE_DECIMALS`] decimals.
pub fn format_value(v: f64) -> String {
    format!("{v:.prec$}", prec = TABLE_DECIMALS)
}

/// For each column, the smallest formatted value (the best), so that ties in the printed digits
/// are all bold.
fn best_cells(ev: &Evaluation) -> [Option<String>; 3] {
    let mut best: [Option<f64>; 3] = [None; 3];
    for r in &ev.results {
        for (b, v) in best.iter_mut().zip(row_values(r)) {
            if let Some(v) = v {
                *b = Some(b.map_or(v, |old: f64| old.min(v)));
            }
        }
    }
    best.map(|b| b.map(format_value))
}

/// The cells of every row, with whether each is the best of its column.
fn cells(ev: &Evaluation) -> Vec<(String, [(String, bool); 3])> {
    let best = best_cells(ev);
    ev.results
        .iter()
        .map(|r| {
            let vals = row_values(r);
            let mut out: [(String, bool); 3] = Default::default();
            for k in 0..3 {
                out[k] = match vals[k] {
                    Some(v) => {
                        let s = format_value(v);
                        let is_best = best[k].as_deref() == Some(s.as_str());
                        (s, is_best)
                    }
                    None => (NOT_A_LOOP.to_owned(), false),
                };
            }
            (r.label.clone(), out)
        })
        .collect()
}

fn notes(ev: &Evaluation) -> Vec<String> {
    let mut n = vec![format!(
        "{} errors against {} ({}); alignment `{}` ({}); association `{}`; time offset {} s.",
        ev.config.errors.name(),
        ev.reference.source.display(),
        ev.reference.format.name(),
        ev.config.align.name(),
        ev.config.align.description(),
        ev.config.association.name(),
        ev.config.time_offset_s,
    )];
    if ev.config.phone_ahead_m > 0.0 {
        n.push(format!(
            "Estimates taken as a phone held {} m ahead of the walker: moved back by that along their motion before comparing.",
            ev.config.phone_ahead_m
        ));
    }
    if ev.config.standstill_s > 0.0 {
        n.push(format!(
            "Per-step estimates stand still through pauses longer than {} s: the position is held until one step period before the next step.",
            ev.config.standstill_s
        ));
    }
    if ev.config.align != crate::align::AlignMode::None {
        for r in &ev.results {
            let t = &r.ref_from_est;
            n.push(format!(
                "`{}`: ref_from_est yaw {:.3} deg, translation ({:.3}, {:.3}, {:.3}) m, scale {:.4}; {} pairs, {} reference points dropped.",
                r.label,
                t.yaw_deg(),
                t.translation.x,
                t.translation.y,
                t.translation.z,
                t.scale,
                r.stats.n,
                r.dropped
            ));
        }
    }
    if let Some(l) = ev.loop_note() {
        n.push(format!("Loop error {NOT_A_LOOP}: {l}."));
    } else {
        for r in &ev.results {
            if let Some(l) = &r.loop_note {
                n.push(format!("Loop error of `{}` {NOT_A_LOOP}: {l}.", r.label));
            }
        }
    }
    n
}

/// The Markdown table, followed by notes on the alignment and the loop.
pub fn table_markdown(ev: &Evaluation) -> String {
    let mut s = format!(
        "| | {} |\n|---|---:|---:|---:|\n",
        TABLE_COLUMNS.join(" | ")
    );
    for (label, row) in cells(ev) {
        let label = label.replace('|', "\\|");
        let cols: Vec<String> = row
            .iter()
            .map(|(v, best)| if *best { format!("**{v}**") } else { v.clone() })
            .collect();
        s.push_str(&format!("| {label} | {} |\n", cols.join(" | ")));
    }
    s.push('\n');
    for n in notes(ev) {
        s.push_str("- ");
        s.push_str(&n);
        s.push('\n');
    }
    s
}

/// The CSV table: `method,RMSE(m),Max Error(m),Loop Error(m)`, loop error empty when the
/// reference is not a loop.
///
/// # Errors
/// CSV serialisation errors (none in practice).
pub fn table_csv(ev: &Evaluation) -> Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let csv_err = |e: csv::Error| EvalError::Config(format!("csv: {e}"));
    let mut header = vec!["method"];
    header.extend(TABLE_COLUMNS);
    w.write_record(&header).map_err(csv_err)?;
    for r in &ev.results {
        let mut rec = vec![r.label.clone()];
        rec.extend(
            row_values(r)
                .iter()
                .map(|v| v.map(format_value).unwrap_or_default()),
        );
        w.write_record(&rec).map_err(csv_err)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| EvalError::Config(format!("csv: {e}")))?;
    String::from_utf8(bytes).map_err(|e| EvalError::Config(format!("csv: {e}")))
}

/// The per-step errors of every estimate as CSV `label,step,t,error` (metres, seconds): the
/// data of the error-vs-step and CDF plots.
///
/// # Errors
/// CSV serialisation errors (none in practice).
pub fn step_errors_csv(ev: &Evaluation) -> Result<String> {
    let csv_err = |e: csv::Error| EvalError::Config(format!("csv: {e}"));
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(["label", "step", "t", "error"])
        .map_err(csv_err)?;
    for r in &ev.results {
        for s in &r.step_errors {
            w.write_record([
                r.label.clone(),
                s.step.to_string(),
                format!("{:.6}", s.t),
                format!("{:.6}", s.error),
            ])
            .map_err(csv_err)?;
        }
    }
    let bytes = w
        .into_inner()
        .map_err(|e| EvalError::Config(format!("csv: {e}")))?;
    String::from_utf8(bytes).map_err(|e| EvalError::Config(format!("csv: {e}")))
}

/// Escapes LaTeX special characters of a label.
pub fn tex_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '\\' => out.push_str("\\textbackslash{}"),
            '&' | '%' | '$' | '#' | '_' | '{' | '}' => {
                out.push('\\');
                out.push(c);
            }
            '~' => out.push_str("\\textasciitilde{}"),
            '^' => out.push_str("\\textasciicircum{}"),
            _ => out.push(c),
        }
    }
    out
}

/// The LaTeX table, in the layout of the paper's Tables I-III.
pub fn table_tex(ev: &Evaluation) -> String {
    let mut s =
        String::from("\\begin{table}[t]\n  \\renewcommand\\arraystretch{1.25}\n  \\centering\n");
    let caption = match ev.config.errors {
        crate::metrics::ErrorDims::Horizontal => "Horizontal positioning error statistics",
        crate::metrics::ErrorDims::Full3d => "3-D positioning error statistics",
    };
    s.push_str(&format!(
        "  \\caption{{{caption} (alignment: {})}}\n  \\label{{tab:reloc-pdr-eval}}\n",
        ev.config.align.name()
    ));
    s.push_str("  \\begin{tabular}{p{55pt}<{\\centering}p{48pt}<{\\centering}p{48pt}<{\\centering}p{48pt}<{\\centering}}\n");
    s.push_str(&format!(
        "    \\hline\n     & {} \\\\ \\hline\n",
        TABLE_COLUMNS.join(" & ")
    ));
    for (label, row) in cells(ev) {
        let cols: Vec<String> = row
            .iter()
            .map(|(v, best)| {
                if *best {
                    format!("\\textbf{{{v}}}")
                } else {
                    v.clone()
                }
            })
            .collect();
        s.push_str(&format!(
            "    {} & {} \\\\ \n",
            tex_escape(&label),
            cols.join(" & ")
        ));
    }
    s.push_str("    \\hline\n  \\end{tabular}\n\\end{table}\n");
    s
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    write_atomic(path, |w| {
        w.write_all(text.as_bytes())
            .map_err(|e| reloc_pdr_core::Error::io(path, e))
    })?;
    Ok(())
}

/// Writes `metrics.json`, `table.md`, `table.csv`, `table.tex` and `step_errors.csv` into
/// `out_dir` (each file atomically) and returns their paths.
///
/// # Errors
/// I/O errors naming the file.
pub fn write_reports(ev: &Evaluation, out_dir: &Path) -> Result<Vec<PathBuf>> {
    let json = serde_json::to_string_pretty(&metrics_json(ev))
        .map_err(|e| EvalError::Config(format!("metrics.json: {e}")))?;
    let files = [
        ("metrics.json", json + "\n"),
        ("table.md", table_markdown(ev)),
        ("table.csv", table_csv(ev)?),
        ("table.tex", table_tex(ev)),
        ("step_errors.csv", step_errors_csv(ev)?),
    ];
    let mut written = Vec::new();
    for (name, text) in files {
        let path = out_dir.join(name);
        write_text(&path, &text)?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;
    use crate::align::Similarity;
    use crate::evaluate::EvalConfig;
    use crate::metrics::ErrorStats;
    use crate::reference::{RefPoint, Reference, ReferenceFormat};

    fn result(label: &str, rmse: f64, max: f64, loop_error: Option<f64>) -> EstimateResult {
        EstimateResult {
            label: label.into(),
            source: format!("{label}.csv").into(),
            ref_from_est: Similarity::identity(),
            stats: ErrorStats {
                rmse,
                max,
                mean: rmse,
                median: rmse,
                n: 3,
            },
            loop_error,
            loop_note: None,
            distance: 100.0,
            dropped: 0,
            pairs: vec![],
            errors: vec![],
            step_errors: vec![],
            aligned: vec![],
            aligned_origin: None,
        }
    }

    fn evaluation(is_loop: bool) -> Evaluation {
        let end = if is_loop { 0.0 } else { 20.0 };
        let points = vec![
            RefPoint {
                t: 0.0,
                x: 0.0,
                y: 0.0,
                z: None,
                id: None,
            },
            RefPoint {
                t: 1.0,
                x: end,
                y: 0.0,
                z: None,
                id: None,
            },
        ];
        let reference =
            Reference::new("ref.csv".into(), ReferenceFormat::Markers, points, vec![]).unwrap();
        let l = |v: f64| is_loop.then_some(v);
        Evaluation {
            reference,
            config: EvalConfig::default(),
            results: vec![
                result("PDR", 5.59514, 8.40821, l(4.44191)),
                result("Ours_v2", 0.20786, 0.44352, l(0.19549)),
            ],
        }
    }

    #[test]
    fn markdown_table_bolds_the_best_of_each_column() {
        let md = table_markdown(&evaluation(true));
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(lines[0], "| | RMSE(m) | Max Error(m) | Loop Error(m) |");
        assert_eq!(lines[2], "| PDR | 5.5951 | 8.4082 | 4.4419 |");
        assert_eq!(
            lines[3],
            "| Ours_v2 | **0.2079** | **0.4435** | **0.1955** |"
        );
    }

    #[test]
    fn tables_say_when_the_reference_is_not_a_loop() {
        let ev = evaluation(false);
        let md = table_markdown(&ev);
        assert!(md.contains("| PDR | 5.5951 | 8.4082 | n/a |"), "{md}");
        assert!(md.contains("not a loop"), "{md}");
        let csv = table_csv(&ev).unwrap();
        assert_eq!(csv, "method,RMSE(m),Max Error(m),Loop Error(m)\nPDR,5.5951,8.4082,\nOurs_v2,0.2079,0.4435,\n");
        let j = metrics_json(&ev);
        assert!(j["estimates"][0]["loop_error"].is_null());
        assert!(j["loop_note"].as_str().unwrap().contains("20.000 m"));
    }

    #[test]
    fn tex_table_follows_the_paper_layout() {
        let tex = table_tex(&evaluation(true));
        assert!(
            tex.contains("     & RMSE(m) & Max Error(m) & Loop Error(m) \\\\ \\hline\n"),
            "{tex}"
        );
        assert!(
            tex.contains(
                "    Ours\\_v2 & \\textbf{0.2079} & \\textbf{0.4435} & \\textbf{0.1955} \\\\ \n"
            ),
            "{tex}"
        );
        assert!(
            tex.contains("    PDR & 5.5951 & 8.4082 & 4.4419 \\\\ \n"),
            "{tex}"
        );
    }

    #[test]
    fn metrics_json_keeps_the_documented_keys() {
        let j = metrics_json(&evaluation(true));
        assert_eq!(j["alignment"], "none");
        assert_eq!(j["reference"]["format"], "markers");
        let e = &j["estimates"][1];
        for key in [
            "label",
            "rmse",
            "max",
            "mean",
            "median",
            "loop_error",
            "n",
            "distance",
        ] {
            assert!(!e[key].is_null(), "{key}");
        }
        assert_eq!(e["rmse"], 0.20786);
        assert_eq!(e["n"], 3);
    }
}
