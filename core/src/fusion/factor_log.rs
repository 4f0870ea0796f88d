//! The factor log: every factor and update of a 2-D position graph in insertion order, so that
//! GTSAM's ISAM2 (or any solver) can replay exactly the same problem.
//!
//! CSV header `kind,i,j,z0,z1,s0,s1,robust,c`; rows:
//! - `prior2,i,,x,y,sx,sy,ROBUST,C`: a Point2 prior/fix on node `i` (a GTSAM `PriorFactorPoint2`
//!   with `Diagonal.Sigmas([sx, sy])`, wrapped in `Robust(ROBUST(C))` unless ROBUST is `none`);
//! - `between2,i,j,dx,dy,sx,sy,none,`: `x_j - x_i = [dx, dy]` (`BetweenFactorPoint2`);
//! - `update,i,,,,,,,`: run one solver update; `i` is the newest node;
//! - `solver,,,RT,WT,FT,ITER,NEW,`: the settings of the solver that made the log (first row):
//!   [`SmootherConfig`]'s relinearize, weight and wildfire thresholds, iterations per update,
//!   and the weight new robust factors start with (`at_estimate|least_squares`);
//! - `init2,i,,x,y,,,,`: node `i` is introduced at `[x, y]` by the `between2` that follows (the
//!   first node of a rebuilt graph), instead of at the origin;
//! - `converge,i,,TOL,PASSES,,,,`: the final convergence pass
//!   ([`super::smoother::ChainSmoother::converge`] with that tolerance and at most that many
//!   passes).
//!
//! ROBUST is one of `none|tukey|huber|cauchy`, C the kernel constant on the whitened residual
//! (empty for `none`). Numbers are written in Rust's shortest round-trip form, so a reader gets
//! bit-identical values. Nodes are introduced in order: node 0 by the first row, node `j` by a
//! `between2` from `j - 1` (or a `prior2` on `j` when `j` is the next node); its initial value is
//! the prediction from the previous node's estimate (or the prior's value).

use std::io::Write;
use std::path::Path;

use super::robust::{Kernel, KernelKind};
use super::smoother::SmootherConfig;
use crate::io::{csv_with_header, numbered_records, parse_f64, write_atomic};
use crate::{Error, Result};

/// Header of the factor log.
pub const FACTOR_LOG_HEADER: [&str; 9] = ["kind", "i", "j", "z0", "z1", "s0", "s1", "robust", "c"];

/// One row of the factor log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LogRow {
    /// A Point2 prior (or ReLoc fix) on node `i`.
    Prior2 {
        /// Node.
        i: usize,
        /// Measured position, metres.
        z: [f64; 2],
        /// Sigmas, metres.
        sigma: [f64; 2],
        /// Robust kernel.
        kernel: Kernel,
    },
    /// A Point2 between factor `x_j - x_i = d`.
    Between2 {
        /// Earlier node.
        i: usize,
        /// Later node.
        j: usize,
        /// Increment, metres.
        d: [f64; 2],
        /// Sigmas, metres.
        sigma: [f64; 2],
    },
    /// One solver update; `i` is the newest node.
    Update {
        /// Newest node.
        i: usize,
    },
    /// The solver settings the log was made with.
    Solver(SmootherConfig),
    /// The initial value of node `i`, introduced by the next `between2`.
    Init2 {
        /// Node.
        i: usize,
        /// Initial value, metres.
        x: [f64; 2],
    },
    /// The final convergence pass.
    Converge {
        /// Newest node.
        i: usize,
        /// Tolerance, metres.
        tolerance: f64,
        /// Passes at most.
        max_passes: usize,
    },
}

/// Writes a factor log atomically.
///
/// # Errors
/// I/O errors naming `path`.
pub fn write_factor_log(path: &Path, rows: &[LogRow]) -> Result<()> {
    write_atomic(path, |w| {
        let io = |e| Error::io(path, e);
        writeln!(w, "{}", FACTOR_LOG_HEADER.join(",")).map_err(io)?;
        for row in rows {
            match row {
                LogRow::Prior2 {
                    i,
                    z,
                    sigma,
                    kernel,
                } => {
                    let c = if kernel.kind == KernelKind::None {
                        String::new()
                    } else {
                        kernel.c.to_string()
                    };
                    writeln!(
                        w,
                        "prior2,{i},,{},{},{},{},{},{c}",
                        z[0], z[1], sigma[0], sigma[1], kernel.kind
                    )
                    .map_err(io)?
                }
                LogRow::Between2 { i, j, d, sigma } => writeln!(
                    w,
                    "between2,{i},{j},{},{},{},{},none,",
                    d[0], d[1], sigma[0], sigma[1]
                )
                .map_err(io)?,
                LogRow::Update { i } => writeln!(w, "update,{i},,,,,,,").map_err(io)?,
                LogRow::Solver(c) => writeln!(
                    w,
                    "solver,,,{},{},{},{},{},",
                    c.relinearize_threshold,
                    c.weight_threshold,
                    c.wildfire_threshold,
                    c.max_iterations,
                    c.new_factor_weight.name()
                )
                .map_err(io)?,
                LogRow::Init2 { i, x } => {
                    writeln!(w, "init2,{i},,{},{},,,,", x[0], x[1]).map_err(io)?
                }
                LogRow::Converge {
                    i,
                    tolerance,
                    max_passes,
                } => writeln!(w, "converge,{i},,{tolerance},{max_passes},,,,").map_err(io)?,
            }
        }
        Ok(())
    })
}

fn parse_index(text: &str, path: &Path, line: usize, field: &str) -> Result<usize> {
    text.trim().parse::<usize>().map_err(|_| {
        Error::parse(
            path,
            line,
            field,
            format!("`{}` is not a node index", text.trim()),
        )
    })
}

fn parse_sigma(text: &str, path: &Path, line: usize, field: &str) -> Result<f64> {
    let v = parse_f64(text, path, line, field)?;
    if v <= 0.0 {
        return Err(Error::parse(path, line, field, "sigma must be positive"));
    }
    Ok(v)
}

/// A factor log read from a file: its rows and the file line of each.
#[derive(Debug, Clone, PartialEq)]
pub struct FactorLogFile {
    /// The rows, in order.
    pub rows: Vec<LogRow>,
    /// The file line (1-based) of each row.
    pub lines: Vec<usize>,
}

/// Reads a factor log.
///
/// # Errors
/// [`Error::Parse`] naming line and field for a malformed row; [`Error::Invalid`] for a log
/// without rows.
pub fn read_factor_log(path: &Path) -> Result<FactorLogFile> {
    let mut rdr = csv_with_header(path, &FACTOR_LOG_HEADER)?;
    let mut rows = Vec::new();
    let mut lines = Vec::new();
    for (line, rec) in numbered_records(&mut rdr, path)? {
        let rec = rec.map_err(|e| Error::parse(path, line, "row", e.to_string()))?;
        if rec.len() != FACTOR_LOG_HEADER.len() {
            return Err(Error::parse(
                path,
                line,
                "row",
                format!("{} fields, expected {}", rec.len(), FACTOR_LOG_HEADER.len()),
            ));
        }
        let kind = rec[0].trim();
        let row = match kind {
            "prior2" => {
                let robust: KernelKind = rec[7]
                    .parse()
                    .map_err(|m: String| Error::parse(path, line, "robust", m))?;
                let c = if robust == KernelKind::None {
                    if !rec[8].trim().is_empty() {
                        return Err(Error::parse(
                            path,
                            line,
                            "c",
                            format!(
                                "`{}` given, but robust `none` takes no kernel width (leave c empty)",
                                rec[8].trim()
                            ),
                        ));
                    }
                    0.0
                } else {
                    parse_f64(&rec[8], path, line, "c")?
                };
                let kernel = Kernel::new(robust, c)
                    .map_err(|e| Error::parse(path, line, "c", e.to_string()))?;
                LogRow::Prior2 {
                    i: parse_index(&rec[1], path, line, "i")?,
                    z: [
                        parse_f64(&rec[3], path, line, "z0")?,
                        parse_f64(&rec[4], path, line, "z1")?,
                    ],
                    sigma: [
                        parse_sigma(&rec[5], path, line, "s0")?,
                        parse_sigma(&rec[6], path, line, "s1")?,
                    ],
                    kernel,
                }
            }
            "between2" => {
                if rec[7].trim() != "none" {
                    return Err(Error::parse(
                        path,
                        line,
                        "robust",
                        "between2 rows carry no kernel (`none`)",
                    ));
                }
                LogRow::Between2 {
                    i: parse_index(&rec[1], path, line, "i")?,
                    j: parse_index(&rec[2], path, line, "j")?,
                    d: [
                        parse_f64(&rec[3], path, line, "z0")?,
                        parse_f64(&rec[4], path, line, "z1")?,
                    ],
                    sigma: [
                        parse_sigma(&rec[5], path, line, "s0")?,
                        parse_sigma(&rec[6], path, line, "s1")?,
                    ],
                }
            }
            "update" => LogRow::Update {
                i: parse_index(&rec[1], path, line, "i")?,
            },
            "solver" => {
                if !rows.is_empty() {
                    return Err(Error::parse(
                        path,
                        line,
                        "kind",
                        "the solver row must be the first row",
                    ));
                }
                let config = SmootherConfig {
                    relinearize_threshold: parse_f64(&rec[3], path, line, "z0")?,
                    weight_threshold: parse_f64(&rec[4], path, line, "z1")?,
                    wildfire_threshold: parse_f64(&rec[5], path, line, "s0")?,
                    max_iterations: parse_index(&rec[6], path, line, "s1")?,
                    new_factor_weight: rec[7]
                        .trim()
                        .parse()
                        .map_err(|m: String| Error::parse(path, line, "robust", m))?,
                };
                config
                    .validate()
                    .map_err(|e| Error::parse(path, line, "row", e.to_string()))?;
                LogRow::Solver(config)
            }
            "init2" => LogRow::Init2 {
                i: parse_index(&rec[1], path, line, "i")?,
                x: [
                    parse_f64(&rec[3], path, line, "z0")?,
                    parse_f64(&rec[4], path, line, "z1")?,
                ],
            },
            "converge" => LogRow::Converge {
                i: parse_index(&rec[1], path, line, "i")?,
                tolerance: parse_f64(&rec[3], path, line, "z0")?,
                max_passes: parse_index(&rec[4], path, line, "z1")?,
            },
            other => {
                return Err(Error::parse(
                    path,
                    line,
                    "kind",
                    format!("`{other}` is not one of prior2|between2|update|solver|init2|converge"),
                ))
            }
        };
        rows.push(row);
        lines.push(line);
    }
    if rows.is_empty() {
        return Err(Error::invalid(path, "no factor rows"));
    }
    Ok(FactorLogFile { rows, lines })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_bit_exact() {
        let rows = vec![
            LogRow::Solver(SmootherConfig::default()),
            LogRow::Init2 {
                i: 0,
                x: [1.0 / 7.0, -2.5],
            },
            LogRow::Between2 {
                i: 0,
                j: 1,
                d: [0.1 + 0.2, -1.0 / 3.0],
                sigma: [0.1, 0.123456789012345],
            },
            LogRow::Prior2 {
                i: 1,
                z: [12.345678901234567, -3.0e-17],
                sigma: [0.5, 0.5],
                kernel: Kernel::NONE,
            },
            LogRow::Update { i: 1 },
            LogRow::Prior2 {
                i: 1,
                z: [1.0, 2.0],
                sigma: [0.7, 0.7],
                kernel: Kernel::tukey(4.685),
            },
            LogRow::Converge {
                i: 1,
                tolerance: 1e-6,
                max_passes: 20,
            },
        ];
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("log.csv");
        write_factor_log(&p, &rows).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains("\nupdate,1,,,,,,,\n"), "{text}");
        assert!(
            text.contains("prior2,1,,1,2,0.7,0.7,tukey,4.685\n"),
            "{text}"
        );
        assert!(text.contains(",none,\n"), "{text}");
        assert!(
            text.contains("\nsolver,,,0.001,0.0001,0.000001,8,least_squares,\n"),
            "{text}"
        );
        assert!(text.contains("\nconverge,1,,0.000001,20,,,,\n"), "{text}");
        assert_eq!(read_factor_log(&p).unwrap().rows, rows);
    }

    #[test]
    fn malformed_rows_name_line_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("log.csv");
        let head = FACTOR_LOG_HEADER.join(",");
        for (body, field) in [
            ("between2,0,1,x,0,1,1,none,", "z0"),
            ("prior2,0,,0,0,-1,1,none,", "s0"),
            ("prior2,0,,0,0,1,1,welsch,1", "robust"),
            ("prior2,0,,0,0,1,1,none,abc", "c"),
            ("prior2,0,,0,0,1,1,tukey,", "c"),
            ("loop,0,,,,,,,", "kind"),
            ("update,a,,,,,,,", "i"),
            ("update,1", "row"),
            ("solver,,,0.001,0.0001,0.000001,8,least_squares,", "kind"),
            ("converge,1,,0.1,x,,,,", "z1"),
            ("init2,0,,1,y,,,,", "z1"),
        ] {
            std::fs::write(&p, format!("{head}\nupdate,0,,,,,,,\n{body}\n")).unwrap();
            let e = read_factor_log(&p).unwrap_err().to_string();
            assert!(e.contains(":3:") && e.contains(field), "{body}: {e}");
            // Blank lines before the row still count.
            std::fs::write(&p, format!("{head}\nupdate,0,,,,,,,\n\n\n{body}\n")).unwrap();
            let e = read_factor_log(&p).unwrap_err().to_string();
            assert!(e.contains(":5:") && e.contains(field), "{body}: {e}");
        }
    }
}
