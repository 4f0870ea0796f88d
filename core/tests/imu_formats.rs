//! Detection and loading of the non-CSV formats through `imu::load`, on small synthetic files
//! with known content (the real recordings are in `imu_real.rs`).

use std::path::Path;

use reloc_pdr_core::imu::{detect_format, load, ImuFormat, DEFAULT_RATE_HZ};
use reloc_pdr_core::Error;

const HUMOLIRE_HEADER: &str = "x-calibrated.txt\n\nAll values are in SI units.\nhttp://x\n\n\
                               elapsed-time-system elapsed-time-sensor x y z\n";

/// A humolire folder: acc at 400 Hz from 0.0 s, gyro at 400 Hz from 0.1 s, linear signals.
fn humolire(dir: &Path, gyro: bool) {
    let mut acc = HUMOLIRE_HEADER.to_owned();
    let mut gyr = HUMOLIRE_HEADER.to_owned();
    for k in 0..800 {
        let t = k as f64 * 0.0025;
        acc.push_str(&format!("{:.4} {t:.4} {} 0 9.8\n", t + 0.002, t));
        let tg = t + 0.1;
        gyr.push_str(&format!("{:.4} {tg:.4} 0 0 {}\n", tg + 0.002, -tg));
    }
    std::fs::write(dir.join("accelerometer-calibrated.txt"), acc).unwrap();
    if gyro {
        std::fs::write(dir.join("gyroscope-calibrated.txt"), gyr).unwrap();
    }
}

#[test]
fn humolire_folder_or_file_loads_on_common_span() {
    let d = tempfile::tempdir().unwrap();
    humolire(d.path(), true);
    assert_eq!(detect_format(d.path()).unwrap(), ImuFormat::Humolire);
    let acc_file = d.path().join("accelerometer-calibrated.txt");
    assert_eq!(detect_format(&acc_file).unwrap(), ImuFormat::Humolire);
    for path in [d.path(), acc_file.as_path()] {
        let r = load(path, None, DEFAULT_RATE_HZ).unwrap();
        assert_eq!(r.source, d.path());
        assert!(r.has_gyro);
        assert!((r.samples[0].t - 0.1).abs() < 1e-12);
        // acc ends at 1.9975 s: grid 0.10 .. 1.99.
        assert_eq!(r.samples.len(), 190);
        for s in &r.samples {
            assert!((s.acc[0] - s.t).abs() < 1e-9 && (s.gyro[2] + s.t).abs() < 1e-9);
        }
    }
}

#[test]
fn humolire_missing_gyro_or_folder_is_io() {
    let d = tempfile::tempdir().unwrap();
    humolire(d.path(), false);
    let e = load(d.path(), None, DEFAULT_RATE_HZ).unwrap_err();
    assert!(matches!(e, Error::Io { .. }) && e.to_string().contains("gyroscope-calibrated"));
    let missing = d.path().join("nope");
    let e = load(&missing, Some(ImuFormat::Humolire), DEFAULT_RATE_HZ).unwrap_err();
    assert!(
        matches!(e, Error::Io { .. }) && e.to_string().contains("nope"),
        "{e}"
    );
}

#[test]
fn getsensordata_log_loads_with_gaps_reported() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("logfile.txt");
    let mut body = String::from("% LogFile created by the 'GetSensorData' App\n%\n");
    // 50 Hz, sensor clock 1000 s ahead of the app clock; samples 2.0-3.0 s missing.
    for k in (0..250).filter(|k| !(100..150).contains(k)) {
        let t = k as f64 * 0.02;
        body.push_str(&format!(
            "ACCE;{:.3};{:.3};{t};0;9.8;3\n",
            t + 0.004,
            t + 1000.0
        ));
        body.push_str(&format!(
            "GYRO;{:.3};{:.3};0;0;{t};3\n",
            t + 0.014,
            t + 1000.01
        ));
        if k % 25 == 0 {
            body.push_str(&format!(
                "MAGN;{t:.3};{:.3};10;20;30;3\nPOSI;{t:.3};1;40.1;-3.2;0;0\n",
                t + 1000.0
            ));
        }
    }
    std::fs::write(&p, body).unwrap();
    assert_eq!(detect_format(&p).unwrap(), ImuFormat::GetSensorData);
    let r = load(&p, None, DEFAULT_RATE_HZ).unwrap();
    assert!(r.has_gyro);
    // On the app clock: 1000 s removed, 0.004 s of the least latency kept.
    assert!((r.samples[0].t - 0.014).abs() < 1e-9, "{}", r.samples[0].t);
    // The accelerometer gap (1.984..3.004) and the gyroscope gap (1.994..3.014) merge.
    assert_eq!(r.gaps.len(), 1, "{:?}", r.gaps);
    assert!((r.gaps[0].start - 1.984).abs() < 1e-6, "{:?}", r.gaps);
    assert!((r.gaps[0].end - 3.014).abs() < 1e-6, "{:?}", r.gaps);
    for s in &r.samples {
        let t_sensor = s.t - 0.004;
        assert!((s.acc[0] - t_sensor).abs() < 1e-9, "{s:?}");
        assert!((s.gyro[2] - (t_sensor - 0.01)).abs() < 1e-9, "{s:?}");
    }
}

#[test]
fn oxford_file_loads_and_errors_name_line() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("walk.csv");
    let body: String = (0..300)
        .map(|k| {
            format!(
                "{},1.0,2.0,9.5,0,{},0\n",
                5_000_000_000_i64 + k * 10_000_000,
                k / 50
            )
        })
        .collect();
    std::fs::write(&p, &body).unwrap();
    let r = load(&p, None, DEFAULT_RATE_HZ).unwrap();
    assert!(!r.has_gyro);
    assert_eq!(r.samples.len(), 300);
    assert_eq!(r.samples[299].acc, [1.0, 2.0, 9.5]);
    std::fs::write(&p, format!("{body}6000000000,1.0,oops,9.5,0,0,0\n")).unwrap();
    let e = load(&p, Some(ImuFormat::Oxford), DEFAULT_RATE_HZ)
        .unwrap_err()
        .to_string();
    assert!(e.contains("walk.csv:301") && e.contains("`accy`"), "{e}");
}

#[test]
fn truncated_and_corrupted_inputs_never_panic() {
    let samples = [
        "# c\nt,ax,ay,az,gx,gy,gz\n0,0.1,0.2,9.8,0,0,0\n0.01,0.1,0.2,9.8,0,0,0.5\n0.02,1,2,3,4,5,6\n",
        "% c\nACCE;0.1;5.1;0.1;0.2;9.8;3\nGYRO;0.11;5.11;0;0;1;3\nACCE;0.2;5.2;0;0;9;\n\
         GYRO;0.21;5.21;0;0;1\nWIFI;0.3;x\"y;aa:bb;-50\n",
        "1000000000,1,2,3,0,0,0\n1010000000,4,5,6,0,1,0\n1020000000,4,5,6,0,1,0\n",
        "376184715063,3,-0.35,5.67,8.48\n376194710427,3,-0.42,5.80,8.30\n376204700844,3,1,2,3\n",
    ];
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("input");
    let mut outcomes = [0usize; 2];
    for text in samples {
        let bytes = text.as_bytes();
        for cut in 0..=bytes.len() {
            for corrupt in [None, Some(b'\xff'), Some(b',')] {
                let mut body = bytes[..cut].to_vec();
                if let (Some(c), Some(last)) = (corrupt, body.last_mut()) {
                    *last = c;
                }
                std::fs::write(&p, &body).unwrap();
                for format in [None].into_iter().chain(ImuFormat::ALL.map(Some)) {
                    outcomes[load(&p, format, DEFAULT_RATE_HZ).is_ok() as usize] += 1;
                }
            }
        }
    }
    // Both outcomes occur: complete files load, truncated ones fail cleanly.
    assert!(outcomes[0] > 0 && outcomes[1] > 0, "{outcomes:?}");
}
