//! Relocalization on a synthetic scene with known ground truth (no network: the "features" are
//! exact projections of 3-D points with noisy copies of each point's random descriptor, plus
//! clutter keypoints). Retrieval (VLAD), clusters, matching (the XFeat preset), PnP, the prior
//! and the aliasing check all run for real.
#![allow(clippy::unwrap_used)]

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use reloc_pdr_core::features::lighterglue::{self, LighterGluePool};
use reloc_pdr_core::features::{FeatureKind, Features, Keypoint};
use reloc_pdr_core::relocalization::{
    AliasingCheck, DbImage, FeatureModelId, GlobalSource, LocalizationMap, PositionPrior,
    QueryCamera, RelocConfig, Relocalizer,
};
use reloc_pdr_core::retrieval::{train_vocabulary, vlad, GlobalIndex, KMeansConfig};

const DIM: usize = 64;

fn unit(v: &mut [f32]) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    v.iter_mut().for_each(|x| *x /= n);
}

fn gauss(rng: &mut ChaCha8Rng) -> f32 {
    // Box-Muller.
    let (a, b): (f32, f32) = (rng.random::<f32>().max(1e-7), rng.random());
    (-2.0 * a.ln()).sqrt() * (std::f32::consts::TAU * b).cos()
}

fn camera() -> QueryCamera {
    QueryCamera::pinhole(640, 480, 492.8, 492.8, 320.0, 240.0)
}

/// A camera at `(x, y, 1.4)` looking along map `yaw`, level (OpenCV axes).
fn cam_from_world(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
    let (s, c) = yaw.sin_cos();
    let fwd = Vector3::new(c, s, 0.0);
    let down = -Vector3::z();
    let right = down.cross(&fwd);
    let r = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[right, down, fwd]));
    let world_from_cam = Isometry3::from_parts(
        Translation3::new(x, y, 1.4),
        UnitQuaternion::from_rotation_matrix(&r),
    );
    world_from_cam.inverse()
}

struct Scene {
    points: Vec<Point3<f64>>,
    desc: Vec<Vec<f32>>,
}

fn scene(rng: &mut ChaCha8Rng) -> Scene {
    // A corridor 30 m long, 3 m wide, 2.6 m high: points on both walls and the end walls.
    let mut points = Vec::new();
    for _ in 0..6000 {
        let x = rng.random::<f64>() * 34.0 - 2.0;
        let z = rng.random::<f64>() * 2.6;
        let y = if rng.random::<bool>() { 1.5 } else { -1.5 };
        points.push(Point3::new(x, y, z));
    }
    for _ in 0..600 {
        let y = rng.random::<f64>() * 3.0 - 1.5;
        let z = rng.random::<f64>() * 2.6;
        points.push(Point3::new(32.0, y, z));
        points.push(Point3::new(-2.0, y, z));
    }
    let desc = points
        .iter()
        .map(|_| {
            let mut d: Vec<f32> = (0..DIM).map(|_| gauss(rng)).collect();
            unit(&mut d);
            d
        })
        .collect();
    Scene { points, desc }
}

/// What a camera sees: keypoints, descriptors (noisy copies), point index per keypoint;
/// `clutter` extra keypoints with random descriptors.
fn observe(
    s: &Scene,
    pose: &Isometry3<f64>,
    rng: &mut ChaCha8Rng,
    px_noise: f64,
    clutter: usize,
) -> (Features, Vec<Option<u32>>) {
    let cam = camera();
    let mut kps = Vec::new();
    let mut descriptors = Vec::new();
    let mut pids = Vec::new();
    for (i, p) in s.points.iter().enumerate() {
        let pc = pose * p;
        if pc.z < 0.3 || pc.z > 14.0 {
            continue;
        }
        let Some(px) = cam.project(&pc) else { continue };
        if px[0] < 0.0 || px[1] < 0.0 || px[0] > 640.0 || px[1] > 480.0 {
            continue;
        }
        kps.push(Keypoint {
            x: (px[0] + f64::from(gauss(rng)) * px_noise) as f32,
            y: (px[1] + f64::from(gauss(rng)) * px_noise) as f32,
            score: 1.0,
        });
        let mut d: Vec<f32> = s.desc[i].iter().map(|v| v + 0.02 * gauss(rng)).collect();
        unit(&mut d);
        descriptors.extend(d);
        pids.push(Some(i as u32));
    }
    for _ in 0..clutter {
        kps.push(Keypoint {
            x: rng.random::<f32>() * 640.0,
            y: rng.random::<f32>() * 480.0,
            score: 0.5,
        });
        let mut d: Vec<f32> = (0..DIM).map(|_| gauss(rng)).collect();
        unit(&mut d);
        descriptors.extend(d);
        pids.push(None);
    }
    (
        Features {
            keypoints: kps,
            descriptors,
            dim: DIM,
            width: 640,
            height: 480,
        },
        pids,
    )
}

fn build_map(s: &Scene, rng: &mut ChaCha8Rng) -> LocalizationMap {
    let mut images = Vec::new();
    for k in 0..31 {
        let pose = cam_from_world(k as f64, 0.0, 0.0);
        let (features, point_of_keypoint) = observe(s, &pose, rng, 0.3, 300);
        images.push(DbImage {
            image_id: k + 1,
            name: format!("db{k:03}.png"),
            camera: camera(),
            cam_from_world: pose,
            features,
            point_of_keypoint,
        });
    }
    // The walk back: cameras looking along -x.
    for k in 0..31 {
        let pose = cam_from_world(30.0 - k as f64, 0.3, std::f64::consts::PI);
        let (features, point_of_keypoint) = observe(s, &pose, rng, 0.3, 300);
        images.push(DbImage {
            image_id: 100 + k,
            name: format!("back{k:03}.png"),
            camera: camera(),
            cam_from_world: pose,
            features,
            point_of_keypoint,
        });
    }
    let sample: Vec<f32> = images
        .iter()
        .flat_map(|im| im.features.descriptors.iter().copied())
        .collect();
    let vocabulary = train_vocabulary(
        &sample,
        DIM,
        &KMeansConfig {
            k: 16,
            max_samples: 20_000,
            ..KMeansConfig::default()
        },
    )
    .unwrap();
    let vectors: Vec<Vec<f32>> = images
        .iter()
        .map(|im| vlad(&vocabulary, &im.features.descriptors).unwrap())
        .collect();
    let global = GlobalIndex::new(vocabulary.k * DIM, &vectors).unwrap();
    let sets: Vec<std::collections::HashSet<u32>> = images
        .iter()
        .map(|im| im.point_of_keypoint.iter().flatten().copied().collect())
        .collect();
    let covisibility = (0..images.len())
        .map(|i| {
            let mut l: Vec<(usize, u32)> = (0..images.len())
                .filter(|&j| j != i)
                .map(|j| (j, sets[i].intersection(&sets[j]).count() as u32))
                .filter(|(_, n)| *n > 0)
                .collect();
            l.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            l
        })
        .collect();
    LocalizationMap {
        feature_model: FeatureModelId {
            name: "xfeat".into(),
            sha256: "synthetic".into(),
        },
        feature_kind: FeatureKind::XFeat,
        images,
        points: s.points.clone(),
        global_source: GlobalSource::Vlad(vocabulary),
        global,
        covisibility,
        max_keypoints: None,
    }
}

fn errors(pose: &Isometry3<f64>, truth: &Isometry3<f64>) -> (f64, f64) {
    let c = pose.inverse().translation.vector;
    let g = truth.inverse().translation.vector;
    (
        (c - g).norm(),
        pose.rotation.angle_to(&truth.rotation).to_degrees(),
    )
}

#[test]
fn synthetic_corridor_recall_prior_and_aliasing_check() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let s = scene(&mut rng);
    let map = Arc::new(build_map(&s, &mut rng));
    let reloc = Relocalizer::new(map.clone(), RelocConfig::default()).unwrap();

    let mut good = 0;
    let mut queries = Vec::new();
    let n = 20;
    for _ in 0..n {
        let x = 1.0 + rng.random::<f64>() * 27.0;
        let y = rng.random::<f64>() * 1.4 - 0.7;
        let yaw = (rng.random::<f64>() - 0.5) * 0.5;
        let truth = cam_from_world(x, y, yaw);
        let (f, _) = observe(&s, &truth, &mut rng, 0.7, 800);
        let out = reloc.localize_features(&f, &camera(), None).unwrap();
        if let Some(p) = &out.pose {
            let (dp, dr) = errors(&p.cam_from_world, &truth);
            if dp <= 0.25 && dr <= 2.0 {
                good += 1;
            } else {
                println!(
                    "query at x {x:.2}: {dp:.3} m {dr:.2} deg, {} inliers, cluster {:?}",
                    p.inliers, out.clusters
                );
            }
            assert!(p.support_distance_m < 8.0 && p.support_angle_deg < 60.0);
        }
        if out.pose.is_none() {
            println!(
                "query at x {x:.2}: not localized {:?} rejected {:?}",
                out.clusters, out.rejected
            );
        }
        assert!(!out.clusters.is_empty() && out.retrieved.len() == 10);
        queries.push((x, y, truth, f));
    }
    let recall = good as f64 / n as f64;
    println!(
        "synthetic corridor: recall (0.25 m, 2 deg) {:.0} %",
        100.0 * recall
    );
    assert!(recall >= 0.9, "recall {recall}");

    // Matching each cluster once against its 3-D points finds the same places.
    let by_points = Relocalizer::new(
        map.clone(),
        RelocConfig {
            match_cluster_points: true,
            ..RelocConfig::default()
        },
    )
    .unwrap();
    let good_points = queries
        .iter()
        .filter(|(_, _, truth, f)| {
            let out = by_points.localize_features(f, &camera(), None).unwrap();
            out.pose.is_some_and(|p| {
                let (dp, dr) = errors(&p.cam_from_world, truth);
                dp <= 0.25 && dr <= 2.0
            })
        })
        .count();
    println!("synthetic corridor, matching against cluster points: {good_points} of {n} within (0.25 m, 2 deg)");
    assert!(good_points as f64 >= 0.9 * n as f64, "{good_points} of {n}");

    // A prior at the truth keeps the answer; a prior 1 m wide somewhere without cameras gives
    // no candidates and no pose.
    let (x, y, truth, f) = &queries[0];
    let near = PositionPrior {
        x: *x,
        y: *y,
        radius: 4.0,
    };
    let out = reloc.localize_features(f, &camera(), Some(&near)).unwrap();
    let cands = out.prior_candidates.unwrap();
    assert!(cands > 0 && cands < map.images.len(), "{cands}");
    let (dp, _) = errors(&out.pose.unwrap().cam_from_world, truth);
    assert!(dp < 0.25, "{dp}");
    assert!(out
        .clusters
        .iter()
        .all(|c| c.size <= RelocConfig::default().prior_max_cluster));
    // With a prior the clusters are capped at `prior_max_cluster`, without at `max_cluster`.
    let small = Relocalizer::new(
        map.clone(),
        RelocConfig {
            prior_max_cluster: 2,
            ..RelocConfig::default()
        },
    )
    .unwrap();
    let with = small.localize_features(f, &camera(), Some(&near)).unwrap();
    assert!(
        with.clusters.iter().all(|c| c.size <= 2),
        "{:?}",
        with.clusters
    );
    let without = small.localize_features(f, &camera(), None).unwrap();
    assert!(
        without.clusters.iter().any(|c| c.size > 2),
        "{:?}",
        without.clusters
    );
    let far = PositionPrior {
        x: 0.0,
        y: 40.0,
        radius: 1.0,
    };
    let out = reloc.localize_features(f, &camera(), Some(&far)).unwrap();
    assert_eq!(out.prior_candidates, Some(0));
    assert!(out.pose.is_none());

    // An aliasing check too strict for any real pose rejects it and reports it as rejected.
    let strict = RelocConfig {
        aliasing: Some(AliasingCheck {
            max_distance_m: 0.01,
            max_angle_deg: 0.01,
        }),
        ..RelocConfig::default()
    };
    let r2 = Relocalizer::new(map.clone(), strict).unwrap();
    let out = r2.localize_features(f, &camera(), None).unwrap();
    assert!(out.pose.is_none());
    let rej = out.rejected.unwrap();
    assert!(rej.inliers > 50);
    assert!(out.clusters.iter().any(|c| c.rejected_by_aliasing));

    // Leave-one-out: a database image, removed from the map, localizes at its own pose.
    let held = map.images[10].clone();
    let loo = Arc::new(map.without_image(10).unwrap());
    let r3 = Relocalizer::new(loo, RelocConfig::default()).unwrap();
    let out = r3
        .localize_features(&held.features, &held.camera, None)
        .unwrap();
    let (dp, dr) = errors(&out.pose.unwrap().cam_from_world, &held.cam_from_world);
    assert!(dp < 0.1 && dr < 1.0, "{dp} m {dr} deg");
}

#[test]
fn bad_maps_and_configs_are_errors() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s = scene(&mut rng);
    let mut map = build_map(&s, &mut rng);
    // Without a recorded budget, the most keypoints of any database image; a query keeps that many.
    let most = map
        .images
        .iter()
        .map(|im| im.features.keypoints.len())
        .max();
    assert_eq!(map.keypoint_budget(), most);
    let reloc = Relocalizer::new(Arc::new(map.clone()), RelocConfig::default()).unwrap();
    assert_eq!(reloc.query_keypoints(), most);
    map.max_keypoints = Some(123);
    assert_eq!(map.keypoint_budget(), Some(123));
    map.max_keypoints = None;
    let no_retrieval = RelocConfig {
        top_k: 0,
        ..RelocConfig::default()
    };
    let no_prior_cluster = RelocConfig {
        prior_max_cluster: 0,
        ..RelocConfig::default()
    };
    for bad in [no_retrieval, no_prior_cluster] {
        assert!(Relocalizer::new(Arc::new(map.clone()), bad).is_err());
    }
    map.images[0].point_of_keypoint.pop();
    let msg = Relocalizer::new(Arc::new(map), RelocConfig::default())
        .unwrap_err()
        .to_string();
    assert!(msg.contains("db000.png"), "{msg}");
}

#[test]
fn lighterglue_is_refused_for_other_features_and_for_point_matching() {
    let model = lighterglue::default_model_path();
    if !model.is_file() {
        assert!(
            std::env::var_os("RELOC_PDR_SHARED").is_none(),
            "{} is missing: run scripts/setup.sh",
            model.display()
        );
        eprintln!("skipping: {} is missing", model.display());
        return;
    }
    let pool = Arc::new(LighterGluePool::new(&model, 1).unwrap());
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s = scene(&mut rng);
    let map = build_map(&s, &mut rng);
    let reloc = |map: &LocalizationMap, config: RelocConfig| {
        Relocalizer::new(Arc::new(map.clone()), config)
            .unwrap()
            .with_lighterglue(pool.clone())
    };
    assert!(reloc(&map, RelocConfig::default()).is_ok());
    let points = RelocConfig {
        match_cluster_points: true,
        ..RelocConfig::default()
    };
    let msg = reloc(&map, points).unwrap_err().to_string();
    assert!(msg.contains("match_cluster_points"), "{msg}");
    let mut superpoint = map;
    superpoint.feature_kind = FeatureKind::SuperPoint;
    superpoint.feature_model.name = "superpoint".into();
    let msg = reloc(&superpoint, RelocConfig::default())
        .unwrap_err()
        .to_string();
    assert!(msg.contains("XFeat") && msg.contains("superpoint"), "{msg}");
}

#[test]
fn a_query_gets_the_same_pose_on_any_thread_and_in_any_order() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let s = scene(&mut rng);
    let map = Arc::new(build_map(&s, &mut rng));
    let reloc = Relocalizer::new(map, RelocConfig::default()).unwrap();
    let queries: Vec<Features> = (0..6)
        .map(|k| {
            let truth = cam_from_world(2.0 + 4.0 * f64::from(k), 0.2, 0.1);
            // Pixel noise and much clutter: RANSAC works on a low inlier ratio.
            observe(&s, &truth, &mut rng, 1.5, 3000).0
        })
        .collect();
    let run = |order: &[usize]| {
        let mut out = vec![None; queries.len()];
        for &k in order {
            let o = reloc
                .localize_features(&queries[k], &camera(), None)
                .unwrap();
            out[k] = Some((o.pose, o.rejected, o.clusters));
        }
        out
    };
    let forward: Vec<usize> = (0..queries.len()).collect();
    let backward: Vec<usize> = forward.iter().rev().copied().collect();
    let here = run(&forward);
    let (a, b) = std::thread::scope(|sc| {
        let a = sc.spawn(|| run(&backward));
        let b = sc.spawn(|| run(&forward));
        (a.join().unwrap(), b.join().unwrap())
    });
    assert!(here.iter().flatten().any(|(p, _, _)| p.is_some()));
    assert_eq!(here, a, "another thread, reverse order");
    assert_eq!(here, b, "another thread, concurrently");
}
