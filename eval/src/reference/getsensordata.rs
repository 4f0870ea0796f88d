//! Ground-truth `POSI` lines of an Android GetSensorData logfile (the IPIN competition logger):
//! `POSI;Timestamp(s);Counter;Latitude(deg);Longitude(deg);FloorID;BuildingID`, `;`-separated,
//! `%` comment lines, every other line type ignored. Lines of 6 fields (no `Counter`) are accepted
//! too; extra trailing fields (extended loggers) are ignored.
//!
//! Latitude/longitude (WGS84) are converted to local east-north metres around the first fix:
//! geodetic -> ECEF (height 0) -> ENU at the first fix, exact on the ellipsoid (no small-angle
//! approximation). x = east, y = north. Floors are kept only as a note: errors are horizontal.

use std::io::BufRead;
use std::path::Path;

use reloc_pdr_core::io::{open_text, parse_f64};

use super::{RefPoint, Reference, ReferenceFormat};
use crate::error::{EvalError, Result};

/// WGS84 semi-major axis, metres.
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;

/// A latitude/longitude fix, degrees (WGS84).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeodeticFix {
    /// Latitude, degrees north.
    pub lat_deg: f64,
    /// Longitude, degrees east.
    pub lon_deg: f64,
}

fn ecef(fix: GeodeticFix) -> [f64; 3] {
    let e2 = WGS84_F * (2.0 - WGS84_F);
    let (lat, lon) = (fix.lat_deg.to_radians(), fix.lon_deg.to_radians());
    let n = WGS84_A / (1.0 - e2 * lat.sin().powi(2)).sqrt();
    [
        n * lat.cos() * lon.cos(),
        n * lat.cos() * lon.sin(),
        n * (1.0 - e2) * lat.sin(),
    ]
}

/// East, north, up (metres) of `fix` in the local tangent frame at `origin` (both at height 0).
pub fn wgs84_to_local_enu(origin: GeodeticFix, fix: GeodeticFix) -> [f64; 3] {
    let (p0, p) = (ecef(origin), ecef(fix));
    let d = [p[0] - p0[0], p[1] - p0[1], p[2] - p0[2]];
    let (lat, lon) = (origin.lat_deg.to_radians(), origin.lon_deg.to_radians());
    let east = -lon.sin() * d[0] + lon.cos() * d[1];
    let north = -lat.sin() * lon.cos() * d[0] - lat.sin() * lon.sin() * d[1] + lat.cos() * d[2];
    let up = lat.cos() * lon.cos() * d[0] + lat.cos() * lon.sin() * d[1] + lat.sin() * d[2];
    [east, north, up]
}

/// Reads the `POSI` lines of a GetSensorData logfile as a reference in local east-north metres.
///
/// # Errors
/// Parse errors naming file, line and field; `Invalid` when there are fewer than two `POSI` lines.
pub fn read_posi(path: &Path) -> Result<Reference> {
    let reader = open_text(path)?;
    let mut origin: Option<GeodeticFix> = None;
    let mut points: Vec<RefPoint> = Vec::new();
    let mut floors: Vec<String> = Vec::new();
    for (i, line) in reader.lines().enumerate() {
        let line_no = i + 1;
        let line = line.map_err(|e| EvalError::io(path, e))?;
        let text = line.trim();
        if !text.starts_with("POSI;") {
            continue;
        }
        let f: Vec<&str> = text.split(';').map(str::trim).collect();
        // Index of latitude: after `POSI;Timestamp;Counter` (7+ fields) or `POSI;Timestamp` (6).
        let (lat_i, id) = match f.len() {
            6 => (2, None),
            n if n >= 7 => (3, Some(f[2].to_owned())),
            n => {
                return Err(EvalError::parse(
                    path,
                    line_no,
                    "row",
                    format!("POSI line has {n} fields, expected POSI;Timestamp;Counter;Latitude;Longitude;FloorID;BuildingID"),
                ))
            }
        };
        let t = parse_f64(f[1], path, line_no, "Timestamp")?;
        let fix = GeodeticFix {
            lat_deg: parse_f64(f[lat_i], path, line_no, "Latitude")?,
            lon_deg: parse_f64(f[lat_i + 1], path, line_no, "Longitude")?,
        };
        if fix.lat_deg.abs() > 90.0 || fix.lon_deg.abs() > 180.0 {
            return Err(EvalError::parse(
                path,
                line_no,
                "Latitude",
                "latitude/longitude out of range",
            ));
        }
        if points.last().is_some_and(|p| t < p.t) {
            return Err(EvalError::parse(
                path,
                line_no,
                "Timestamp",
                "time decreases",
            ));
        }
        let origin = *origin.get_or_insert(fix);
        let [east, north, _] = wgs84_to_local_enu(origin, fix);
        floors.push(f[lat_i + 2].to_owned());
        points.push(RefPoint {
            t,
            x: east,
            y: north,
            z: None,
            id,
        });
    }
    let mut notes = Vec::new();
    if let Some(o) = origin {
        notes.push(format!(
            "POSI: x east, y north in metres around the first fix ({:.8}, {:.8}), WGS84 ENU",
            o.lat_deg, o.lon_deg
        ));
    }
    if floors.windows(2).any(|w| w[0] != w[1]) {
        notes.push("POSI: the walk changes floor; floors are ignored (horizontal errors)".into());
    }
    Reference::new(
        path.to_path_buf(),
        ReferenceFormat::GetSensorData,
        points,
        notes,
    )
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    #[test]
    fn enu_matches_known_geodesic_distances() {
        // 0.001 deg of latitude at 45 deg N: meridian arc 111.1318 m (WGS84 meridian radius of
        // curvature 6 367 381.8 m x 1.745329e-5 rad); the chord differs by < 1 um.
        let o = GeodeticFix {
            lat_deg: 45.0,
            lon_deg: 7.0,
        };
        let p = GeodeticFix {
            lat_deg: 45.001,
            lon_deg: 7.0,
        };
        let [e, n, _] = wgs84_to_local_enu(o, p);
        assert!(e.abs() < 1e-6, "{e}");
        assert!((n - 111.1318).abs() < 1e-3, "{n}");
        // 0.001 deg of longitude on the equator: a x 1.745329e-5 = 111.3195 m east.
        let o = GeodeticFix {
            lat_deg: 0.0,
            lon_deg: 0.0,
        };
        let p = GeodeticFix {
            lat_deg: 0.0,
            lon_deg: 0.001,
        };
        let [e, n, _] = wgs84_to_local_enu(o, p);
        assert!((e - 111.3195).abs() < 1e-3 && n.abs() < 1e-6, "{e} {n}");
    }

    #[test]
    fn reads_posi_lines_and_ignores_others() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("log.txt");
        let text = "% header\nACCE;0.01;1.0;0.1;9.8;0.2;3\nPOSI;1.000;1;40.0;-3.0;0;0\n\
                    GYRO;0.02;1.0;0.0;0.0;0.0;3\nPOSI;5.000;2;40.0001;-3.0;0;0\n";
        std::fs::write(&p, text).unwrap();
        let r = read_posi(&p).unwrap();
        assert_eq!(r.points.len(), 2);
        assert_eq!(r.points[0].x, 0.0);
        assert!((r.points[1].y - 11.1).abs() < 0.05, "{}", r.points[1].y);
        assert_eq!(r.points[1].id.as_deref(), Some("2"));
        std::fs::write(&p, "POSI;1.0;1;40.0;-3.0;0;0\nPOSI;2.0;2;north;-3.0;0;0\n").unwrap();
        let e = read_posi(&p).unwrap_err().to_string();
        assert!(e.contains("log.txt:2") && e.contains("Latitude"), "{e}");
    }
}
