//! The matching presets on real photos: the 29 sequential Lund photos (OpenSfM test data),
//! pairs (i, i+1) and (i, i+2), matches and inliers after fundamental-matrix RANSAC for several
//! match settings. Run with `--nocapture` to see the table.

use reloc_pdr_core::features::matching::{filter_matches, nearest_neighbours, Neighbour};
use reloc_pdr_core::features::verify::VerifyConfig;
use reloc_pdr_core::features::{
    verify_fundamental, Extractor, ExtractorConfig, FeatureKind, Features, MatchConfig,
};
use reloc_pdr_core::shared_data::shared_path;

/// Pair statistics of one setting.
struct Stats {
    pairs: usize,
    matches: f64,
    inliers: f64,
    ratio: f64,
    min_inliers: usize,
}

/// Nearest neighbours of every pair `(i, i + step)`, computed once for all settings.
fn neighbours(feats: &[Features], step: usize) -> Vec<Vec<Neighbour>> {
    (0..feats.len() - step)
        .map(|i| {
            let (a, b) = (&feats[i], &feats[i + step]);
            nearest_neighbours(&a.descriptors, &b.descriptors, a.dim).unwrap()
        })
        .collect()
}

fn measure(feats: &[Features], step: usize, nn: &[Vec<Neighbour>], cfg: &MatchConfig) -> Stats {
    let verify = VerifyConfig::default();
    let (mut m_sum, mut i_sum, mut r_sum, mut min_i, mut n) = (0.0, 0.0, 0.0, usize::MAX, 0);
    for (i, nn) in nn.iter().enumerate() {
        let (a, b) = (&feats[i], &feats[i + step]);
        let m = filter_matches(nn, cfg);
        let v = verify_fundamental(&a.keypoints, &b.keypoints, &m, &verify).unwrap();
        m_sum += m.len() as f64;
        i_sum += v.inliers.len() as f64;
        r_sum += v.inlier_ratio(m.len());
        min_i = min_i.min(v.inliers.len());
        n += 1;
    }
    Stats {
        pairs: n,
        matches: m_sum / n as f64,
        inliers: i_sum / n as f64,
        ratio: r_sum / n as f64,
        min_inliers: min_i,
    }
}

#[test]
fn xfeat_preset_on_lund_pairs() {
    let (Some(model), Some(images)) = (
        shared_path("models/xfeat.onnx"),
        shared_path("data/real-photos/opensfm-lund/images"),
    ) else {
        return;
    };
    let cfg = ExtractorConfig {
        model: Some(model),
        ..ExtractorConfig::new(FeatureKind::XFeat)
    };
    let mut ex = Extractor::new(&cfg).unwrap();
    let feats: Vec<Features> = (1..=29)
        .map(|i| {
            ex.extract_path(&images.join(format!("{i:02}.jpg")))
                .unwrap()
        })
        .collect();
    let mean_kp = feats.iter().map(|f| f.len()).sum::<usize>() as f64 / feats.len() as f64;
    eprintln!("lund: 29 images, mean {mean_kp:.0} keypoints");

    // "mutual only" and "ratio 0.90, not mutual" were measured too (docs/ARCHITECTURE.md); they
    // are left out here because their low inlier ratios make RANSAC the slowest part.
    let settings: [(&str, MatchConfig); 4] = [
        ("preset xfeat (mutual, cos>0.82)", MatchConfig::XFEAT),
        (
            "mutual + ratio 0.95",
            MatchConfig {
                mutual: true,
                ratio: Some(0.95),
                min_similarity: None,
            },
        ),
        (
            "mutual + ratio 0.90",
            MatchConfig {
                mutual: true,
                ratio: Some(0.90),
                min_similarity: None,
            },
        ),
        (
            "mutual + ratio 0.80",
            MatchConfig {
                mutual: true,
                ratio: Some(0.80),
                min_similarity: None,
            },
        ),
    ];
    eprintln!(
        "{:<34} {:>5} {:>6} {:>9} {:>8} {:>8} {:>7}",
        "setting", "step", "pairs", "matches", "inliers", "ratio", "min_inl"
    );
    let mut preset = Vec::new();
    let nn = [neighbours(&feats, 1), neighbours(&feats, 2)];
    for (name, mc) in &settings {
        for step in [1, 2] {
            let s = measure(&feats, step, &nn[step - 1], mc);
            eprintln!(
                "{name:<34} {step:>5} {:>6} {:>9.0} {:>8.0} {:>8.3} {:>7}",
                s.pairs, s.matches, s.inliers, s.ratio, s.min_inliers
            );
            if *mc == MatchConfig::XFEAT {
                preset.push(s);
            }
        }
    }
    // Floors for the preset (measured figures are printed above; see docs/ARCHITECTURE.md).
    let (one, two) = (&preset[0], &preset[1]);
    assert!(
        one.min_inliers >= MIN_INLIERS_STEP1,
        "weakest consecutive pair: {} inliers",
        one.min_inliers
    );
    assert!(
        one.ratio >= MIN_RATIO_STEP1,
        "mean inlier ratio {:.3}",
        one.ratio
    );
    assert!(
        two.min_inliers >= MIN_INLIERS_STEP2,
        "weakest (i, i+2) pair: {} inliers",
        two.min_inliers
    );
}

/// Floors about half of what was measured (226 inliers on the weakest consecutive pair, mean
/// inlier ratio 0.538, 103 on the weakest (i, i+2) pair): a broken decoder, sampling or
/// matcher falls far below them.
const MIN_INLIERS_STEP1: usize = 100;
const MIN_RATIO_STEP1: f64 = 0.35;
const MIN_INLIERS_STEP2: usize = 50;
