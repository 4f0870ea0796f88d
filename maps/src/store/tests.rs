use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use reloc_pdr_core::geometry::Similarity;

use super::*;
use crate::colmap::{Camera, CameraModel};

fn meta() -> MapMeta {
    MapMeta {
        kind: StoreKind::Map,
        feature_model: ModelId {
            name: "xfeat".into(),
            sha256: "ab".repeat(32),
        },
        descriptor_dim: 3,
        global_model: Some(ModelId {
            name: "vlad-k2".into(),
            sha256: "cd".repeat(32),
        }),
        world_from_colmap: Similarity::new(
            2.5,
            Rotation3::from_euler_angles(0.1, 0.2, 0.3),
            Vector3::new(1.0, -2.0, 3.0),
        ),
        scale_known: true,
        gravity_error_deg: Some(0.25),
        max_keypoints: Some(2048),
        build: serde_json::json!({"images": 2}),
    }
}

fn write_sample(path: &std::path::Path, dtype: DescriptorType) {
    let mut w = MapWriter::create(path, dtype).expect("create");
    w.set_meta(&meta()).expect("meta");
    w.add_camera(&Camera {
        camera_id: 1,
        model: CameraModel::Pinhole,
        width: 640,
        height: 480,
        params: vec![500.0, 501.0, 320.0, 240.0],
    })
    .expect("camera");
    for id in 1..=2u32 {
        w.add_image(&ImageRecord {
            image_id: id,
            name: format!("{id:05}.png"),
            camera_id: 1,
            cam_from_world: Isometry3::from_parts(
                Translation3::new(0.5 * id as f64, 0.0, 1.0),
                UnitQuaternion::from_euler_angles(0.0, 0.1 * id as f64, 0.0),
            ),
        })
        .expect("image");
        w.add_features(
            id,
            &ImageFeatures {
                keypoints: vec![[10.5, 20.5], [30.25, 40.0]],
                scores: vec![0.9, 0.5],
                descriptors: vec![1.0, 0.0, 0.0, 0.0, 0.6, 0.8],
                dim: 3,
            },
        )
        .expect("features");
        w.add_global_descriptor(id, &[id as f32, 0.5])
            .expect("global");
    }
    w.add_matches(&MatchRecord {
        image_id1: 1,
        image_id2: 2,
        pairs: vec![[0, 0], [1, 1]],
    })
    .expect("matches");
    w.add_point(&PointRecord {
        point3d_id: 1,
        xyz: Point3::new(1.0, 2.0, 3.0),
        rgb: [1, 2, 3],
        error: 0.5,
        track: vec![
            Observation {
                image_id: 1,
                keypoint_idx: 0,
            },
            Observation {
                image_id: 2,
                keypoint_idx: 0,
            },
        ],
    })
    .expect("point");
    w.add_covisibility(1, 2, 1).expect("covis");
    w.add_tag(&TagRecord {
        tag_id: 3,
        size: 0.16,
        corners: [Point3::new(0.0, 0.0, 0.0); 4],
        views: 2,
        reprojection_rms_px: 0.4,
        edge_residual: 0.01,
    })
    .expect("tag");
    w.add_blob("global_vocabulary", &[1, 2, 3]).expect("blob");
    w.finish().expect("finish");
}

#[test]
fn map_round_trips_with_indexed_lookups() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("map.db");
    write_sample(&path, DescriptorType::F32);
    let map = Map::open(&path).expect("open");
    let m = map.meta();
    assert_eq!(m.feature_model, meta().feature_model);
    assert_eq!(m.global_model, meta().global_model);
    assert!((m.world_from_colmap.scale - 2.5).abs() < 1e-12);
    assert_eq!(m.gravity_error_deg, Some(0.25));
    assert_eq!(m.max_keypoints, Some(2048));
    assert_eq!(map.cameras().expect("cams")[0].params[1], 501.0);
    let ims = map.images().expect("images");
    assert_eq!(ims.len(), 2);
    assert_eq!(ims[1].name, "00002.png");
    let f = map.features(2).expect("features");
    assert_eq!(f.keypoints[1], [30.25, 40.0]);
    assert_eq!(f.descriptors[5], 0.8);
    assert_eq!(map.point_of_keypoint(2, 0).expect("kp"), Some(1));
    assert_eq!(map.point_of_keypoint(2, 1).expect("kp"), None);
    assert_eq!(map.points_of_image(1).expect("pts"), vec![(0, 1)]);
    assert_eq!(map.point(1).expect("p").expect("some").track.len(), 2);
    assert_eq!(
        map.points().expect("points")[0].xyz,
        Point3::new(1.0, 2.0, 3.0)
    );
    assert_eq!(map.covisible(2, 10).expect("covis"), vec![(1, 1)]);
    assert_eq!(map.global_descriptors().expect("g")[1].1, vec![2.0, 0.5]);
    assert_eq!(map.matches().expect("m")[0].pairs, vec![[0, 0], [1, 1]]);
    assert_eq!(map.tags().expect("tags")[0].tag_id, 3);
    assert_eq!(
        map.blob("global_vocabulary").expect("b"),
        Some(vec![1, 2, 3])
    );
    let s = map.stats().expect("stats");
    assert_eq!((s.images, s.points3d, s.observations), (2, 1, 2));
    assert!((s.mean_track_length - 2.0).abs() < 1e-12);
    assert!((s.mean_reprojection_error_px - 0.5).abs() < 1e-12);
    assert!(map.features(9).is_err());
}

#[test]
fn half_float_descriptors_are_close() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("map.db");
    write_sample(&path, DescriptorType::F16);
    let f = Map::open(&path).expect("open").features(1).expect("f");
    assert!((f.descriptors[4] - 0.6).abs() < 1e-3);
}

#[test]
fn other_feature_model_is_refused() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("map.db");
    write_sample(&path, DescriptorType::F32);
    let other = ModelId {
        name: "xfeat".into(),
        sha256: "00".repeat(32),
    };
    let e = Map::open_for_model(&path, &other).expect_err("refused");
    assert!(
        e.to_string().contains("was built with feature model"),
        "{e}"
    );
    assert!(Map::open_for_model(&path, &meta().feature_model).is_ok());
}

#[test]
fn unfinished_writer_leaves_nothing() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("map.db");
    {
        let mut w = MapWriter::create(&path, DescriptorType::F32).expect("create");
        w.set_meta(&meta()).expect("meta");
    }
    assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 0);
    assert!(Map::open(&path).is_err());
}

#[test]
fn not_a_map_is_a_clear_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("junk.db");
    std::fs::write(&path, b"hello, not sqlite at all............").expect("write");
    let e = Map::open(&path).expect_err("junk");
    assert!(e.to_string().contains("junk.db"), "{e}");
}
