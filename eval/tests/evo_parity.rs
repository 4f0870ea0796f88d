//! APE parity with evo (PyPI `evo` 1.38.1) on the TUM files of `../shared/data/tum`.
//!
//! Expected numbers were computed once with evo 1.38.1 (`pip install evo` in a venv), D being
//! the shared folder `data/tum` (here `/work/shared/data/tum`), by exactly these calls:
//!
//! ```text
//! evo_ape tum $D/freiburg1_xyz-groundtruth.txt $D/freiburg1_xyz-rgbdslam.txt -r trans_part --save_results rgbdslam.zip --no_warnings
//! evo_ape tum $D/freiburg1_xyz-groundtruth.txt $D/freiburg1_xyz-rgbdslam.txt -r trans_part --project_to_plane xy --save_results rgbdslamproject_to_planexy.zip --no_warnings
//! evo_ape tum $D/freiburg1_xyz-groundtruth.txt $D/freiburg1_xyz-rgbdslam.txt -r trans_part -a --save_results rgbdslam-a.zip --no_warnings
//! evo_ape tum $D/freiburg1_xyz-groundtruth.txt $D/freiburg1_xyz-rgbdslam.txt -r trans_part -a --project_to_plane xy --save_results rgbdslam-aproject_to_planexy.zip --no_warnings
//! evo_ape tum $D/freiburg1_xyz-groundtruth.txt $D/freiburg1_xyz-rgbdslam_drift_short.txt -r trans_part --save_results rgbdslam_drift_short.zip --no_warnings
//! evo_ape tum $D/freiburg1_xyz-groundtruth.txt $D/freiburg1_xyz-rgbdslam_drift_short.txt -r trans_part --project_to_plane xy --save_results rgbdslam_drift_shortproject_to_planexy.zip --no_warnings
//! evo_ape tum $D/freiburg1_xyz-groundtruth.txt $D/freiburg1_xyz-rgbdslam_drift_short.txt -r trans_part -a --save_results rgbdslam_drift_short-a.zip --no_warnings
//! evo_ape tum $D/freiburg1_xyz-groundtruth.txt $D/freiburg1_xyz-rgbdslam_drift_short.txt -r trans_part -a --project_to_plane xy --save_results rgbdslam_drift_short-aproject_to_planexy.zip --no_warnings
//! evo_ape tum $D/freiburg1_xyz-groundtruth.txt $D/freiburg1_xyz-ORB_kf_mono.txt -r trans_part -as --save_results orb-as.zip --no_warnings
//! evo_ape tum $D/freiburg1_xyz-groundtruth.txt $D/freiburg1_xyz-ORB_kf_mono.txt -r trans_part -as --project_to_plane xy --save_results orb-asproject_to_planexy.zip --no_warnings
//! ```
//!
//! reading `rmse` and `max` from `stats.json` in the zip (full double precision) and the pair
//! count from `error_array.npy`. evo associates by nearest timestamp within `--t_max_diff` 0.01 s
//! (`--association nearest`), `-a` is the 3-D SE(3) Umeyama fit (`se3`), `-as` the Sim(3) fit
//! (`sim3`, for the arbitrary-scale monocular ORB-SLAM keyframes), and
//! `--project_to_plane xy` projects after alignment (horizontal errors).

use reloc_pdr_core::shared_data::shared_path;
use reloc_pdr_eval::align::AlignMode;
use reloc_pdr_eval::associate::Association;
use reloc_pdr_eval::estimate::load_estimate;
use reloc_pdr_eval::evaluate::{evaluate, EvalConfig};
use reloc_pdr_eval::metrics::ErrorDims;
use reloc_pdr_eval::reference::{load_reference, ReferenceFormat};

const TOLERANCE_M: f64 = 1e-6;

struct Case {
    estimate: &'static str,
    align: AlignMode,
    errors: ErrorDims,
    n: usize,
    rmse: f64,
    max: f64,
}

const CASES: [Case; 10] = [
    // evo_ape tum GT freiburg1_xyz-rgbdslam.txt -r trans_part
    Case {
        estimate: "freiburg1_xyz-rgbdslam.txt",
        align: AlignMode::None,
        errors: ErrorDims::Full3d,
        n: 785,
        rmse: 0.020079418378506592,
        max: 0.04328943388403233,
    },
    // ... --project_to_plane xy
    Case {
        estimate: "freiburg1_xyz-rgbdslam.txt",
        align: AlignMode::None,
        errors: ErrorDims::Horizontal,
        n: 785,
        rmse: 0.01859124551773326,
        max: 0.041145655542231964,
    },
    // ... -a
    Case {
        estimate: "freiburg1_xyz-rgbdslam.txt",
        align: AlignMode::Se3,
        errors: ErrorDims::Full3d,
        n: 785,
        rmse: 0.013470088849733695,
        max: 0.03475954589500904,
    },
    // ... -a --project_to_plane xy
    Case {
        estimate: "freiburg1_xyz-rgbdslam.txt",
        align: AlignMode::Se3,
        errors: ErrorDims::Horizontal,
        n: 785,
        rmse: 0.012567861189447221,
        max: 0.03449981156753583,
    },
    // evo_ape tum GT freiburg1_xyz-rgbdslam_drift_short.txt -r trans_part
    Case {
        estimate: "freiburg1_xyz-rgbdslam_drift_short.txt",
        align: AlignMode::None,
        errors: ErrorDims::Full3d,
        n: 40,
        rmse: 0.13200215912495522,
        max: 0.18940887120195826,
    },
    // ... --project_to_plane xy
    Case {
        estimate: "freiburg1_xyz-rgbdslam_drift_short.txt",
        align: AlignMode::None,
        errors: ErrorDims::Horizontal,
        n: 40,
        rmse: 0.10940314905168405,
        max: 0.15900257701056297,
    },
    // ... -a
    Case {
        estimate: "freiburg1_xyz-rgbdslam_drift_short.txt",
        align: AlignMode::Se3,
        errors: ErrorDims::Full3d,
        n: 40,
        rmse: 0.00818994618832733,
        max: 0.014787409707189437,
    },
    // ... -a --project_to_plane xy
    Case {
        estimate: "freiburg1_xyz-rgbdslam_drift_short.txt",
        align: AlignMode::Se3,
        errors: ErrorDims::Horizontal,
        n: 40,
        rmse: 0.006824751937951207,
        max: 0.012964312914579532,
    },
    // evo_ape tum GT freiburg1_xyz-ORB_kf_mono.txt -r trans_part -as
    Case {
        estimate: "freiburg1_xyz-ORB_kf_mono.txt",
        align: AlignMode::Sim3,
        errors: ErrorDims::Full3d,
        n: 32,
        rmse: 0.00975458189868511,
        max: 0.027924001734076016,
    },
    // ... -as --project_to_plane xy
    Case {
        estimate: "freiburg1_xyz-ORB_kf_mono.txt",
        align: AlignMode::Sim3,
        errors: ErrorDims::Horizontal,
        n: 32,
        rmse: 0.008983337477452962,
        max: 0.026758704025704724,
    },
];

#[test]
fn ape_matches_evo() {
    let Some(dir) = shared_path("data/tum") else {
        return;
    };
    let reference = load_reference(&dir.join("freiburg1_xyz-groundtruth.txt"), None).unwrap();
    assert_eq!(reference.format, ReferenceFormat::Tum);
    for case in &CASES {
        let estimate = load_estimate(&dir.join(case.estimate), None).unwrap();
        let cfg = EvalConfig {
            align: case.align,
            association: Association::Nearest,
            errors: case.errors,
            ..EvalConfig::default()
        };
        let ev = evaluate(&reference, &[estimate], &cfg).unwrap();
        let s = ev.results[0].stats;
        let what = format!("{} {:?} {:?}", case.estimate, case.align, case.errors);
        eprintln!(
            "{what}: |drmse| {:.1e} |dmax| {:.1e}",
            (s.rmse - case.rmse).abs(),
            (s.max - case.max).abs()
        );
        assert_eq!(s.n, case.n, "{what}: pair count");
        assert!(
            (s.rmse - case.rmse).abs() < TOLERANCE_M,
            "{what}: rmse {} vs evo {}",
            s.rmse,
            case.rmse
        );
        assert!(
            (s.max - case.max).abs() < TOLERANCE_M,
            "{what}: max {} vs evo {}",
            s.max,
            case.max
        );
    }
}

/// UTM-sized coordinates (x ~ 4.6e5, y ~ 5.4e6 m): aligning the trajectory onto itself moved by
/// 1 km and rotated by 30 degrees about z must give ~0 error (centring keeps the precision).
#[test]
fn georeferenced_self_alignment_keeps_precision() {
    let Some(path) = shared_path("data/tum/georeferenced.tum") else {
        return;
    };
    let reference = load_reference(&path, None).unwrap();
    let mut estimate = load_estimate(&path, None).unwrap();
    let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    for p in &mut estimate.points {
        let q = p.position;
        p.position = nalgebra::Vector3::new(c * q.x - s * q.y + 1000.0, s * q.x + c * q.y, q.z);
    }
    for align in [AlignMode::Se3, AlignMode::Se2] {
        let cfg = EvalConfig {
            align,
            association: Association::Nearest,
            ..EvalConfig::default()
        };
        let ev = evaluate(&reference, &[estimate.clone()], &cfg).unwrap();
        let s = ev.results[0].stats;
        assert_eq!(s.n, 1000);
        assert!(s.max < 1e-6, "{align:?}: max {}", s.max);
    }
}
