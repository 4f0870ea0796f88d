//! Similarity transforms and their least-squares fit (Umeyama 1991), shared by evaluation
//! alignment, map building (tag scale and world frame) and the synthetic scenarios.
//!
//! A [`Similarity`] `b_from_a` maps `p_b = scale · rotation · p_a + translation`. A planar
//! similarity rotates about z and scales x, y only (z is carried through unchanged).
//!
//! Umeyama: with means `μx, μy`, variance `σx² = 1/n Σ|x-μx|²` and covariance
//! `Σxy = 1/n Σ (y-μy)(x-μx)ᵀ = U D Vᵀ`, `R = U S Vᵀ` with `S = diag(1, .., ±1)` (the sign making
//! `R` a rotation, applied to the smallest singular value), `s = tr(D S) / σx²` (1 for rigid),
//! `t = μy - s R μx`.

use nalgebra::{DMatrix, DVector, Matrix3, Point3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// A similarity transform `b_from_a`: `p_b = scale · rotation · p_a + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// Rotation matrix (a proper rotation).
    pub rotation: Matrix3<f64>,
    /// Translation, in the units of frame `b`.
    pub translation: Vector3<f64>,
    /// Scale factor (1 for rigid transforms).
    pub scale: f64,
    /// Planar transform: the rotation is about z and the scale applies to x, y only.
    pub planar: bool,
}

/// JSON form of a 3-D similarity: `{"scale", "rotation" (3x3 row-major), "translation"}`, as
/// `simulate` writes `world_from_colmap` and `map-info --json` reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimilarityJson {
    /// Scale.
    pub scale: f64,
    /// Rotation matrix rows.
    pub rotation: [[f64; 3]; 3],
    /// Translation.
    pub translation: [f64; 3],
}

impl Similarity {
    /// The identity transform.
    pub fn identity() -> Self {
        Similarity {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
            scale: 1.0,
            planar: false,
        }
    }

    /// A 3-D similarity from its parts.
    pub fn new(scale: f64, rotation: Rotation3<f64>, translation: Vector3<f64>) -> Self {
        Similarity {
            rotation: *rotation.matrix(),
            translation,
            scale,
            planar: false,
        }
    }

    /// Maps a vector of frame `a` into frame `b`.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let q = self.rotation * p;
        if self.planar {
            Vector3::new(self.scale * q.x, self.scale * q.y, q.z) + self.translation
        } else {
            q * self.scale + self.translation
        }
    }

    /// Maps a point of frame `a` into frame `b`.
    pub fn apply_point(&self, p: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.apply(&p.coords))
    }

    /// The rotation as a [`Rotation3`] (the matrix is kept orthonormal by construction).
    pub fn rotation3(&self) -> Rotation3<f64> {
        Rotation3::from_matrix_unchecked(self.rotation)
    }

    /// The inverse transform `a_from_b`.
    pub fn inverse(&self) -> Self {
        let r_t = self.rotation.transpose();
        if self.planar {
            let inv_xy = |v: Vector3<f64>| Vector3::new(v.x / self.scale, v.y / self.scale, v.z);
            Similarity {
                rotation: r_t,
                translation: -(r_t * inv_xy(self.translation)),
                scale: 1.0 / self.scale,
                planar: true,
            }
        } else {
            Similarity {
                rotation: r_t,
                translation: -(r_t * self.translation) / self.scale,
                scale: 1.0 / self.scale,
                planar: false,
            }
        }
    }

    /// Composition `self ∘ other`: `c_from_a` for `self = c_from_b`, `other = b_from_a`
    /// (both 3-D).
    pub fn compose(&self, other: &Similarity) -> Similarity {
        Similarity {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation * self.scale + self.translation,
            scale: self.scale * other.scale,
            planar: self.planar && other.planar,
        }
    }

    /// Rotation about z, degrees (the yaw of the rotation, exact for planar transforms).
    pub fn yaw_deg(&self) -> f64 {
        self.rotation[(1, 0)]
            .atan2(self.rotation[(0, 0)])
            .to_degrees()
    }

    /// The JSON form.
    pub fn to_json(&self) -> SimilarityJson {
        let m = &self.rotation;
        SimilarityJson {
            scale: self.scale,
            rotation: [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ],
            translation: [self.translation.x, self.translation.y, self.translation.z],
        }
    }

    /// From the JSON form (a 3-D similarity).
    pub fn from_json(j: &SimilarityJson) -> Self {
        Similarity {
            rotation: Matrix3::from_fn(|r, c| j.rotation[r][c]),
            translation: Vector3::from(j.translation),
            scale: j.scale,
            planar: false,
        }
    }
}

/// Least-squares similarity (Umeyama) mapping `src` onto `dst`, in the first `dim` (2 or 3)
/// coordinates; for `dim = 2` the z coordinate is left unchanged.
///
/// # Errors
/// A message when the point sets differ in size, have fewer than 2 points, or the covariance is
/// degenerate (rank < dim - 1, e.g. all points on a line in 3-D).
pub fn umeyama(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    dim: usize,
    with_scale: bool,
) -> Result<Similarity, String> {
    if src.len() != dst.len() || src.len() < 2 || !(2..=3).contains(&dim) {
        return Err(format!(
            "needs at least 2 pairs, got {}",
            src.len().min(dst.len())
        ));
    }
    let n = src.len() as f64;
    let x = DMatrix::from_fn(dim, src.len(), |r, c| src[c][r]);
    let y = DMatrix::from_fn(dim, dst.len(), |r, c| dst[c][r]);
    let mean_x: DVector<f64> = x.column_mean();
    let mean_y: DVector<f64> = y.column_mean();
    let xc = DMatrix::from_fn(dim, src.len(), |r, c| x[(r, c)] - mean_x[r]);
    let yc = DMatrix::from_fn(dim, dst.len(), |r, c| y[(r, c)] - mean_y[r]);
    let sigma_x = xc.norm_squared() / n;
    let cov = &yc * xc.transpose() / n;
    let svd = cov.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err("SVD failed".into());
    };
    let d = svd.singular_values;
    if d.iter().filter(|&&s| s > f64::EPSILON).count() < dim - 1 {
        return Err("degenerate covariance rank (points collinear or coincident)".into());
    }
    let mut s = DVector::from_element(dim, 1.0);
    if u.determinant() * v_t.determinant() < 0.0 {
        s[d.imin()] = -1.0;
    }
    let r = &u * DMatrix::from_diagonal(&s) * &v_t;
    let scale = if with_scale {
        if sigma_x <= 0.0 {
            return Err("source points coincide: scale undefined".into());
        }
        d.component_mul(&s).sum() / sigma_x
    } else {
        1.0
    };
    let t = &mean_y - &r * &mean_x * scale;
    let mut rotation = Matrix3::identity();
    let mut translation = Vector3::zeros();
    for i in 0..dim {
        translation[i] = t[i];
        for j in 0..dim {
            rotation[(i, j)] = r[(i, j)];
        }
    }
    Ok(Similarity {
        rotation,
        translation,
        scale,
        planar: dim == 2,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    fn cloud() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(4.0, 0.5, 0.2),
            Vector3::new(5.0, 3.0, -0.1),
            Vector3::new(1.0, 6.0, 0.4),
            Vector3::new(-2.0, 2.0, 1.0),
        ]
    }

    fn known() -> Similarity {
        Similarity::new(
            1.7,
            Rotation3::from_euler_angles(0.2, -0.1, 0.7),
            Vector3::new(3.0, -2.0, 0.5),
        )
    }

    fn assert_close(a: &Similarity, b: &Similarity) {
        assert!((a.rotation - b.rotation).norm() < 1e-9, "{a:?} vs {b:?}");
        assert!(
            (a.translation - b.translation).norm() < 1e-9,
            "{a:?} vs {b:?}"
        );
        assert!((a.scale - b.scale).abs() < 1e-9, "{a:?} vs {b:?}");
    }

    #[test]
    fn sim3_and_se3_recover_known_transforms() {
        let truth = known();
        let dst: Vec<_> = cloud().iter().map(|p| truth.apply(p)).collect();
        assert_close(&umeyama(&cloud(), &dst, 3, true).unwrap(), &truth);
        let rigid = Similarity {
            scale: 1.0,
            ..truth
        };
        let dst: Vec<_> = cloud().iter().map(|p| rigid.apply(p)).collect();
        assert_close(&umeyama(&cloud(), &dst, 3, false).unwrap(), &rigid);
    }

    #[test]
    fn se2_and_sim2_recover_planar_transforms_and_keep_z() {
        let planar = Similarity {
            rotation: *Rotation3::from_axis_angle(&Vector3::z_axis(), -2.5).matrix(),
            translation: Vector3::new(-7.0, 11.0, 0.0),
            scale: 0.8,
            planar: true,
        };
        let dst: Vec<_> = cloud().iter().map(|p| planar.apply(p)).collect();
        assert_close(&umeyama(&cloud(), &dst, 2, true).unwrap(), &planar);
        let rigid = Similarity {
            scale: 1.0,
            ..planar
        };
        let dst: Vec<_> = cloud().iter().map(|p| rigid.apply(p)).collect();
        assert_close(&umeyama(&cloud(), &dst, 2, false).unwrap(), &rigid);
    }

    #[test]
    fn inverse_and_compose_undo_each_other() {
        let s = known();
        let p = Vector3::new(0.3, -1.2, 2.0);
        assert!((s.inverse().apply(&s.apply(&p)) - p).norm() < 1e-12);
        assert!((s.compose(&s.inverse()).apply(&p) - p).norm() < 1e-12);
        let planar = Similarity {
            rotation: *Rotation3::from_axis_angle(&Vector3::z_axis(), 0.4).matrix(),
            translation: Vector3::new(1.0, 2.0, 0.0),
            scale: 1.3,
            planar: true,
        };
        assert!((planar.inverse().apply(&planar.apply(&p)) - p).norm() < 1e-12);
        let back = Similarity::from_json(&s.to_json());
        assert_close(&back, &s);
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let line: Vec<_> = (0..4).map(|k| Vector3::new(k as f64, 0.0, 0.0)).collect();
        assert!(umeyama(&line, &line, 3, false).is_err());
        assert!(umeyama(&line[..1], &line[..1], 2, false).is_err());
    }
}
