//! Reports and plots of a full evaluation against a dense (TUM) reference with known errors:
//! every output file is written, the PNGs decode at the documented size and show the data, and
//! the per-step errors come from the reference interpolated at every estimate point.

use std::path::Path;

use nalgebra::Vector3;
use reloc_pdr_eval::estimate::{Estimate, EstimateFormat, EstimatePoint};
use reloc_pdr_eval::evaluate::{evaluate, EvalConfig};
use reloc_pdr_eval::plot::{write_plots, PLOT_SIZE};
use reloc_pdr_eval::reference::{RefPoint, Reference, ReferenceFormat};
use reloc_pdr_eval::report::write_reports;

/// A 20 x 10 m rectangle walked at 1 m/s, sampled every `dt` seconds from `t0`, shifted sideways.
fn rectangle(t0: f64, dt: f64, shift: f64) -> Vec<(f64, Vector3<f64>)> {
    let n = (60.0 / dt) as usize;
    (0..=n)
        .map(|k| {
            let s = k as f64 * dt;
            let (x, y) = if s <= 20.0 {
                (s, 0.0)
            } else if s <= 30.0 {
                (20.0, s - 20.0)
            } else if s <= 50.0 {
                (50.0 - s, 10.0)
            } else {
                (0.0, 60.0 - s)
            };
            (t0 + s, Vector3::new(x + shift, y, 1.0))
        })
        .collect()
}

fn evaluation() -> reloc_pdr_eval::evaluate::Evaluation {
    let points = rectangle(0.0, 0.1, 0.0)
        .into_iter()
        .map(|(t, p)| RefPoint {
            t,
            x: p.x,
            y: p.y,
            z: Some(p.z),
            id: None,
        })
        .collect();
    let reference =
        Reference::new("lidar.tum".into(), ReferenceFormat::Tum, points, vec![]).unwrap();
    let estimate = |label: &str, shift: f64| Estimate {
        label: label.into(),
        source: format!("{label}.csv").into(),
        format: EstimateFormat::TrajectoryCsv,
        points: rectangle(0.0, 0.5, shift)
            .into_iter()
            .enumerate()
            .map(|(k, (t, p))| EstimatePoint {
                t,
                position: Vector3::new(p.x, p.y, 0.0),
                step: k,
            })
            .collect(),
        origin: None,
    };
    evaluate(
        &reference,
        &[estimate("A", 0.2), estimate("B", 0.5)],
        &EvalConfig::default(),
    )
    .unwrap()
}

#[test]
fn dense_reference_gives_per_step_errors() {
    let ev = evaluation();
    assert!(ev.reference.is_loop);
    let a = &ev.results[0];
    assert_eq!(a.step_errors.len(), a.aligned.len());
    // The estimate is the reference shifted by 0.2 m along x at the same times: along-track on
    // two legs, cross-track on the others, the error is the shift everywhere.
    for s in &a.step_errors {
        assert!((s.error - 0.2).abs() < 1e-9, "{s:?}");
    }
    assert!((a.stats.rmse - 0.2).abs() < 1e-9);
    assert!((ev.results[1].stats.max - 0.5).abs() < 1e-9);
}

fn png_pixels(path: &Path) -> image::RgbImage {
    image::open(path).unwrap().to_rgb8()
}

#[test]
fn reports_and_plots_are_written() {
    let ev = evaluation();
    let dir = tempfile::tempdir().unwrap();
    let mut files = write_reports(&ev, dir.path()).unwrap();
    files.extend(write_plots(&ev, dir.path()).unwrap());
    assert_eq!(files.len(), 11);
    for f in &files {
        assert!(std::fs::metadata(f).unwrap().len() > 0, "{}", f.display());
    }
    let steps = std::fs::read_to_string(dir.path().join("step_errors.csv")).unwrap();
    assert!(
        steps.starts_with("label,step,t,error\nA,0,0.000000,0.200000\n"),
        "{steps}"
    );
    assert_eq!(steps.lines().count(), 1 + 2 * 121);
    let tex = std::fs::read_to_string(dir.path().join("table.tex")).unwrap();
    assert!(
        tex.contains("A & \\textbf{0.2000} & \\textbf{0.2000} & \\textbf{0.2000}"),
        "{tex}"
    );
    for name in ["trajectories.png", "error_vs_step.png", "error_cdf.png"] {
        let img = png_pixels(&dir.path().join(name));
        assert_eq!(img.dimensions(), PLOT_SIZE);
        // Mostly white background, with text and data drawn in colour.
        let coloured = img
            .pixels()
            .filter(|p| p.0[0].abs_diff(p.0[1]) > 60)
            .count();
        let white = img.pixels().filter(|p| p.0 == [255, 255, 255]).count();
        assert!(coloured > 500, "{name}: {coloured} coloured pixels");
        assert!(white > img.pixels().count() / 2, "{name}");
    }
    let svg = std::fs::read_to_string(dir.path().join("trajectories.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("x (m)"));
}
