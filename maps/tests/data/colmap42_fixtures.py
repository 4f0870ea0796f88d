"""Writes the COLMAP 4.2 fixtures (pycolmap 4.2.1) of the reader tests:

- colmap42.db, a small database (`colmap_database::a_colmap_4_database_reads`): unlike
  COLMAP 3.8's, its `images` table has no pose-prior columns (priors are in `pose_priors`),
  and it has rigs, frames and a descriptor `type`;
- colmap42_model/{text,bin}, a two-image model with rigs and frames
  (`colmap_model::a_colmap_4_model_reads`).

Run from this folder:

    python3 -m venv /tmp/pc && /tmp/pc/bin/pip install pycolmap==4.2.1 numpy
    /tmp/pc/bin/python colmap42_fixtures.py
"""

import os

import numpy as np
import pycolmap

PATH = "colmap42.db"
if os.path.exists(PATH):
    os.remove(PATH)
rng = np.random.default_rng(7)
db = pycolmap.Database.open(PATH)
camera = pycolmap.Camera(
    model="SIMPLE_RADIAL", width=640, height=480, params=[500.0, 320.0, 240.0, 0.01]
)
camera_id = db.write_camera(camera)
counts = {"a.png": 12, "b.png": 9}
ids = {}
for name, n in counts.items():
    ids[name] = db.write_image(pycolmap.Image(name=name, camera_id=camera_id))
    keypoints = rng.uniform([0, 0], [640, 480], size=(n, 2)).astype(np.float32)
    db.write_keypoints(ids[name], keypoints)
    data = rng.integers(0, 256, size=(n, 128), dtype=np.uint8)
    db.write_descriptors(
        ids[name], pycolmap.FeatureDescriptors(pycolmap.FeatureExtractorType.SIFT, data)
    )
a, b = ids["a.png"], ids["b.png"]
matches = np.array([[i, i] for i in range(7)], dtype=np.uint32)
db.write_matches(a, b, matches)
geometry = pycolmap.TwoViewGeometry()
geometry.config = pycolmap.TwoViewGeometryConfiguration.CALIBRATED
geometry.inlier_matches = matches[:5]
geometry.E = np.array([[0.0, -1.0, 0.2], [1.0, 0.0, -0.3], [-0.2, 0.3, 0.0]])
geometry.F = geometry.E
db.write_two_view_geometry(a, b, geometry)
db.close()
print(PATH, {name: ids[name] for name in counts})

model = pycolmap.Reconstruction()
model.add_camera_with_trivial_rig(
    pycolmap.Camera(
        model="PINHOLE", width=640, height=480, params=[500.0, 500.0, 320.0, 240.0], camera_id=1
    )
)
for i, name in enumerate(["a.png", "b.png"], start=1):
    image = pycolmap.Image(name=name, camera_id=1, image_id=i)
    image.points2D = pycolmap.Point2DList(
        [pycolmap.Point2D(np.array([100.0 + i, 200.0])), pycolmap.Point2D(np.array([300.0, 100.0 + i]))]
    )
    cam_from_world = pycolmap.Rigid3d(
        pycolmap.Rotation3d(np.array([0.0, 0.0, 0.0, 1.0])), np.array([0.1 * i, 0.0, 0.0])
    )
    model.add_image_with_trivial_frame(image, cam_from_world)
track = pycolmap.Track()
track.add_element(1, 0)
track.add_element(2, 0)
model.add_point3D(np.array([0.0, 0.0, 5.0]), track, np.array([10, 20, 30], dtype=np.uint8))
for kind in ["text", "bin"]:
    os.makedirs(f"colmap42_model/{kind}", exist_ok=True)
model.write_text("colmap42_model/text")
model.write_binary("colmap42_model/bin")
print("colmap42_model", model.summary())
