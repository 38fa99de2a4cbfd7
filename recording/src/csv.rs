//! Samples and attitudes as CSV, for data from other tools and for spreadsheets.
//!
//! **Reading** ([`read_csv`]): a header row, then one row per sample. Columns are found by name
//! (case-insensitive, surrounding spaces ignored); other columns are ignored, so a file from
//! another tool works as long as it has these:
//!
//! | column | meaning | |
//! |---|---|---|
//! | `t_ns` or `t_s` | device time, ns (integer) or s | required (`t_ns` wins when both are there) |
//! | `gyr_x gyr_y gyr_z` | angular rate, rad/s, body frame (x fwd, y left, z up) | required |
//! | `acc_x acc_y acc_z` | specific force, m/s² (+g up at rest) | required |
//! | `mag_x mag_y mag_z` | magnetic field, a.u. | optional |
//! | `q_w q_x q_y q_z` | reference orientation, scalar first, body → ENU; `NaN` or empty = none | optional |
//! | `seq` | sequence number | optional (default: the row index from 0) |
//! | `t_host_ns`, `t_host_measured_ns`, `time_unsynced`, `temperature_c`, `status_word` | host arrival and measurement times (monotonic), 1 when the measurement time's fit had not converged, temperature, device status | optional |
//! | `est_q_w … est_status` | an estimate, as [`write_samples_csv`] writes it | optional |
//!
//! A file without gyro and accelerometer columns but with `q_w q_x q_y q_z` is an *estimate*
//! file, as [`write_attitudes_csv`] (`attitude fuse … -o out.csv`) writes it: there the
//! quaternion is the estimate, and the file has attitudes but no samples.
//!
//! **Writing**: [`write_samples_csv`] writes every sample with the input columns above (so the
//! file can be read, fused or imported again) and, where one is given, its estimate in `est_…`
//! columns; [`write_attitudes_csv`] writes only estimates: `seq t_ns t_s q_w q_x q_y q_z roll_deg
//! pitch_deg yaw_deg bias_x_radps bias_y_radps bias_z_radps status`. Numbers are written in
//! Rust's shortest round-trip form, so a value read back is the same `f64`.
//!
//! ```
//! use recording::csv::read_csv_from;
//! let text = "t_s,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,q_w,q_x,q_y,q_z\n\
//!             0.01,0,0,0.1,0,0,9.81,1,0,0,0\n\
//!             0.02,0,0,0.1,0,0,9.81,NaN,NaN,NaN,NaN\n";
//! let data = read_csv_from(text.as_bytes(), "example.csv".as_ref())?;
//! assert_eq!(data.samples.len(), 2);
//! assert_eq!(data.samples[1].t_device_ns, 20_000_000);
//! assert!(data.samples[0].has(shared::SampleFlags::REFERENCE));
//! assert!(!data.samples[1].has(shared::SampleFlags::REFERENCE));
//! # Ok::<(), recording::csv::CsvError>(())
//! ```

use shared::frames::rpy_from_quat;
use shared::{Attitude, AttitudeStatus, ImuSample, SampleFlags};
use std::collections::HashMap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

/// What can go wrong reading or writing CSV.
#[derive(Debug, thiserror::Error)]
pub enum CsvError {
    /// The file could not be opened, read or written.
    #[error("cannot {op} {path}: {source}")]
    Io {
        /// What was attempted.
        op: &'static str,
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file is empty or has a header and no rows.
    #[error("{path}: {what}")]
    Empty {
        /// The file.
        path: PathBuf,
        /// What is missing.
        what: &'static str,
    },
    /// A required column is not in the header.
    #[error("{path}: no column {column} ({meaning}); the header has: {found}")]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column(s) looked for, e.g. "`t_s` or `t_ns`".
        column: String,
        /// What the column holds.
        meaning: &'static str,
        /// The columns the header does have, comma-separated.
        found: String,
    },
    /// A cell is not a number of the expected kind.
    #[error("{path}: line {line}, column {column}: {value:?} is not {expected}")]
    BadNumber {
        /// The file.
        path: PathBuf,
        /// Line in the file, from 1 (the header is line 1).
        line: u64,
        /// The column's name.
        column: &'static str,
        /// The cell's text.
        value: String,
        /// What was expected.
        expected: &'static str,
    },
    /// The CSV itself is malformed (a row with a different number of cells, bad UTF-8, …).
    #[error("{path}: {source}")]
    Format {
        /// The file.
        path: PathBuf,
        /// Why (the csv crate's message names the line).
        #[source]
        source: csv::Error,
    },
}

/// What a CSV file held.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CsvData {
    /// One sample per row (empty for an estimate file).
    pub samples: Vec<ImuSample>,
    /// The estimates, for rows that have one.
    pub attitudes: Vec<Attitude>,
}

/// Reads `path`; see the module docs for the columns.
pub fn read_csv(path: &Path) -> Result<CsvData, CsvError> {
    let file = crate::input::open_input(path).map_err(|source| CsvError::Io {
        op: "open",
        path: path.to_owned(),
        source,
    })?;
    read_csv_from(BufReader::with_capacity(1 << 20, file), path)
}

/// Reads CSV from `input`; `path` only names it in errors.
pub fn read_csv_from<R: Read>(input: R, path: &Path) -> Result<CsvData, CsvError> {
    let mut data = CsvData::default();
    visit_csv_from(input, path, usize::MAX, &mut |samples, attitudes| {
        data.samples.extend(samples);
        data.attitudes.extend(attitudes);
        ControlFlow::Continue(())
    })?;
    Ok(data)
}

/// Reads `path` as [`read_csv`] does, but streamed: the samples and attitudes of every `rows`
/// rows go to `sink`, in order, so the memory does not grow with the file; `Break` stops.
/// Returns the rows read.
pub fn visit_csv(path: &Path, rows: usize, sink: CsvSink<'_>) -> Result<u64, CsvError> {
    let file = crate::input::open_input(path).map_err(|source| CsvError::Io {
        op: "open",
        path: path.to_owned(),
        source,
    })?;
    visit_csv_from(BufReader::with_capacity(1 << 20, file), path, rows, sink)
}

/// Where [`visit_csv`] hands its rows: samples and attitudes of a batch of rows.
pub type CsvSink<'a> = &'a mut dyn FnMut(Vec<ImuSample>, Vec<Attitude>) -> ControlFlow<()>;

/// As [`visit_csv`], from `input`; `path` only names it in errors.
pub fn visit_csv_from<R: Read>(
    input: R,
    path: &Path,
    rows: usize,
    sink: CsvSink<'_>,
) -> Result<u64, CsvError> {
    let format = |source| CsvError::Format {
        path: path.to_owned(),
        source,
    };
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .has_headers(true)
        .from_reader(input);
    let header = reader.headers().map_err(format)?.clone();
    if header.is_empty() || (header.len() == 1 && header[0].is_empty()) {
        return Err(CsvError::Empty {
            path: path.to_owned(),
            what: "the file is empty: expected a header row naming the columns",
        });
    }
    let columns = Columns::find(&header, path)?;
    let mut data = CsvData::default();
    let mut record = csv::StringRecord::new();
    let mut index: u64 = 0;
    let mut in_batch = 0usize;
    while reader.read_record(&mut record).map_err(format)? {
        let line = record.position().map_or(index + 2, |p| p.line());
        let row = Row {
            record: &record,
            line,
            path,
        };
        columns.parse(&row, index, &mut data)?;
        index += 1;
        in_batch += 1;
        if in_batch >= rows {
            in_batch = 0;
            let batch = std::mem::take(&mut data);
            if sink(batch.samples, batch.attitudes).is_break() {
                return Ok(index);
            }
        }
    }
    if index == 0 {
        return Err(CsvError::Empty {
            path: path.to_owned(),
            what: "the file has a header but no data rows",
        });
    }
    if !(data.samples.is_empty() && data.attitudes.is_empty()) {
        let _ = sink(data.samples, data.attitudes);
    }
    Ok(index)
}

/// Most header columns an error lists, and most characters of each: a header of a megabyte
/// (a binary file read as CSV, a runaway line) is named, not echoed.
const LISTED_COLUMNS: usize = 32;
const LISTED_NAME_CHARS: usize = 40;

/// The header's columns for an error message, bounded (see [`LISTED_COLUMNS`]).
fn header_listing(header: &csv::StringRecord) -> String {
    let mut names: Vec<String> = header
        .iter()
        .take(LISTED_COLUMNS)
        .map(|h| {
            let chars = h.chars().count();
            if chars > LISTED_NAME_CHARS {
                let cut: String = h.chars().take(LISTED_NAME_CHARS).collect();
                format!("`{cut}…` ({chars} characters)")
            } else {
                format!("`{h}`")
            }
        })
        .collect();
    if header.len() > LISTED_COLUMNS {
        names.push(format!("and {} more", header.len() - LISTED_COLUMNS));
    }
    names.join(", ")
}

/// Column indexes of one header.
#[derive(Debug)]
struct Columns {
    t_ns: Option<usize>,
    t_s: Option<usize>,
    seq: Option<usize>,
    /// Gyro and accelerometer: `Some` for a sample file, `None` for an estimate file.
    imu: Option<([usize; 3], [usize; 3])>,
    mag: Option<[usize; 3]>,
    /// `q_*`: the reference in a sample file, the estimate in an estimate file.
    q: Option<[usize; 4]>,
    t_host_ns: Option<usize>,
    t_host_measured_ns: Option<usize>,
    time_unsynced: Option<usize>,
    temperature: Option<usize>,
    status_word: Option<usize>,
    /// `movement` (BROAD): 0 marks a sample the data set's metric leaves out.
    movement: Option<usize>,
    estimate: Option<EstimateColumns>,
}

/// Where an estimate's columns are.
#[derive(Debug)]
struct EstimateColumns {
    q: [usize; 4],
    rpy_deg: Option<[usize; 3]>,
    bias: Option<[usize; 3]>,
    status: Option<usize>,
}

const GYR: [&str; 3] = ["gyr_x", "gyr_y", "gyr_z"];
const ACC: [&str; 3] = ["acc_x", "acc_y", "acc_z"];
const MAG: [&str; 3] = ["mag_x", "mag_y", "mag_z"];
const Q: [&str; 4] = ["q_w", "q_x", "q_y", "q_z"];
const RPY_DEG: [&str; 3] = ["roll_deg", "pitch_deg", "yaw_deg"];
const BIAS: [&str; 3] = ["bias_x_radps", "bias_y_radps", "bias_z_radps"];
const EST_Q: [&str; 4] = ["est_q_w", "est_q_x", "est_q_y", "est_q_z"];
const EST_RPY_DEG: [&str; 3] = ["est_roll_deg", "est_pitch_deg", "est_yaw_deg"];
const EST_BIAS: [&str; 3] = ["est_bias_x_radps", "est_bias_y_radps", "est_bias_z_radps"];

impl Columns {
    fn find(header: &csv::StringRecord, path: &Path) -> Result<Self, CsvError> {
        let mut by_name: HashMap<String, usize> = HashMap::new();
        for (i, name) in header.iter().enumerate() {
            // The first of two equal names wins.
            by_name.entry(name.to_ascii_lowercase()).or_insert(i);
        }
        let one = |name: &str| by_name.get(name).copied();
        let found = || header_listing(header);
        let missing = |column: String, meaning: &'static str| CsvError::MissingColumn {
            path: path.to_owned(),
            column,
            meaning,
            found: found(),
        };
        // A group of columns: all there, none there, or an error naming the first missing one.
        fn group<const N: usize>(
            one: &dyn Fn(&str) -> Option<usize>,
            names: [&str; N],
        ) -> Result<Option<[usize; N]>, String> {
            let idx = names.map(one);
            if idx.iter().all(Option::is_none) {
                return Ok(None);
            }
            let mut out = [0; N];
            for (k, (i, name)) in idx.iter().zip(names).enumerate() {
                match i {
                    Some(i) => out[k] = *i,
                    None => return Err(format!("`{name}`")),
                }
            }
            Ok(Some(out))
        }
        let t_ns = one("t_ns");
        let t_s = one("t_s");
        if t_ns.is_none() && t_s.is_none() {
            return Err(missing(
                "`t_s` or `t_ns`".to_owned(),
                "device time in s or ns",
            ));
        }
        let gyr = group(&one, GYR).map_err(|c| missing(c, "angular rate, rad/s"))?;
        let acc = group(&one, ACC).map_err(|c| missing(c, "specific force, m/s²"))?;
        let q = group(&one, Q).map_err(|c| missing(c, "orientation quaternion, scalar first"))?;
        let imu = match (gyr, acc) {
            (Some(g), Some(a)) => Some((g, a)),
            (None, None) if q.is_some() => None,
            (None, _) => return Err(missing("`gyr_x`".to_owned(), "angular rate, rad/s")),
            (Some(_), None) => return Err(missing("`acc_x`".to_owned(), "specific force, m/s²")),
        };
        let mag = group(&one, MAG).map_err(|c| missing(c, "magnetic field, a.u."))?;
        let estimate = if imu.is_some() {
            let q = group(&one, EST_Q).map_err(|c| missing(c, "estimated orientation"))?;
            match q {
                None => None,
                Some(q) => Some(EstimateColumns {
                    q,
                    rpy_deg: group(&one, EST_RPY_DEG)
                        .map_err(|c| missing(c, "estimated roll/pitch/yaw, degrees"))?,
                    bias: group(&one, EST_BIAS)
                        .map_err(|c| missing(c, "estimated gyro bias, rad/s"))?,
                    status: one("est_status"),
                }),
            }
        } else {
            q.map(|q| {
                Ok::<_, CsvError>(EstimateColumns {
                    q,
                    rpy_deg: group(&one, RPY_DEG)
                        .map_err(|c| missing(c, "roll/pitch/yaw, degrees"))?,
                    bias: group(&one, BIAS).map_err(|c| missing(c, "gyro bias, rad/s"))?,
                    status: one("status"),
                })
            })
            .transpose()?
        };
        Ok(Self {
            t_ns,
            t_s,
            seq: one("seq"),
            imu,
            mag,
            q: if imu.is_some() { q } else { None },
            t_host_ns: one("t_host_ns"),
            t_host_measured_ns: one("t_host_measured_ns"),
            time_unsynced: one("time_unsynced"),
            temperature: one("temperature_c"),
            status_word: one("status_word"),
            movement: one("movement"),
            estimate,
        })
    }

    fn parse(&self, row: &Row<'_>, index: u64, data: &mut CsvData) -> Result<(), CsvError> {
        let seq = match self.seq {
            Some(i) => row.uint(i, "seq")?.unwrap_or(index),
            None => index,
        };
        let t_device_ns = match (self.t_ns, self.t_s) {
            (Some(i), _) => row
                .uint(i, "t_ns")?
                .ok_or_else(|| row.bad(i, "t_ns", "an integer number of ns"))?,
            (None, Some(i)) => row.seconds_as_ns(i, "t_s")?,
            (None, None) => 0, // Columns::find refuses this
        };
        if let Some((gyr, acc)) = self.imu {
            let mut s = ImuSample {
                seq,
                t_device_ns,
                flags: SampleFlags::ACC | SampleFlags::GYRO,
                ..ImuSample::default()
            };
            s.gyro_radps = row.required3(gyr, GYR)?;
            s.acc_mps2 = row.required3(acc, ACC)?;
            if let Some(m) = self.mag {
                let v = row.optional(m, MAG)?;
                if v.iter().all(|x| x.is_finite()) {
                    s.mag_au = v;
                    s.flags |= SampleFlags::MAG;
                }
            }
            if let Some(q) = self.q {
                let v = row.optional(q, Q)?;
                if v.iter().all(|x| x.is_finite()) {
                    s.reference_q = v;
                    s.flags |= SampleFlags::REFERENCE;
                }
            }
            if let Some(i) = self.t_host_ns {
                s.t_host_ns = row.uint(i, "t_host_ns")?.unwrap_or(0);
            }
            if let Some(i) = self.movement {
                match row.uint(i, "movement")? {
                    Some(0) => s.flags |= SampleFlags::UNSCORED,
                    Some(1) | None => {}
                    Some(_) => return Err(row.bad(i, "movement", "0 or 1")),
                }
            }
            if let Some(i) = self.t_host_measured_ns {
                s.t_host_measured_ns = row.uint(i, "t_host_measured_ns")?.unwrap_or(0);
            }
            if let Some(i) = self.time_unsynced {
                if row.uint(i, "time_unsynced")?.unwrap_or(0) != 0 {
                    s.flags |= SampleFlags::TIME_UNSYNCED;
                }
            }
            if let Some(i) = self.temperature {
                let [t] = row.optional([i], ["temperature_c"])?;
                if t.is_finite() {
                    s.temperature_c = t;
                    s.flags |= SampleFlags::TEMPERATURE;
                }
            }
            if let Some(i) = self.status_word {
                if let Some(w) = row.uint(i, "status_word")? {
                    s.status_word = u32::try_from(w)
                        .map_err(|_| row.bad(i, "status_word", "a 32-bit unsigned integer"))?;
                    s.flags |= SampleFlags::STATUS;
                }
            }
            data.samples.push(s);
        }
        if let Some(e) = &self.estimate {
            let (q_names, rpy_names, bias_names, status_name) = if self.imu.is_some() {
                (EST_Q, EST_RPY_DEG, EST_BIAS, "est_status")
            } else {
                (Q, RPY_DEG, BIAS, "status")
            };
            let q = row.optional(e.q, q_names)?;
            if q.iter().all(|x| x.is_finite()) {
                let rpy_rad = match e.rpy_deg {
                    Some(c) => row.optional(c, rpy_names)?.map(f64::to_radians),
                    None => rpy_from_quat(q),
                };
                let status = match e.status {
                    Some(i) => row.uint(i, status_name)?.unwrap_or(0),
                    None => 0,
                };
                data.attitudes.push(Attitude {
                    seq,
                    t_device_ns,
                    q,
                    rpy_rad,
                    gyro_bias_radps: match e.bias {
                        Some(c) => row.optional(c, bias_names)?,
                        None => [0.0; 3],
                    },
                    status: AttitudeStatus::from_bits_retain(u32::try_from(status).map_err(
                        |_| row.bad(e.status.unwrap_or(0), status_name, "a 32-bit status word"),
                    )?),
                    ..Attitude::default()
                });
            }
        }
        Ok(())
    }
}

/// One data row, for parsing cells with errors that name the line and column.
struct Row<'a> {
    record: &'a csv::StringRecord,
    line: u64,
    path: &'a Path,
}

impl Row<'_> {
    fn cell(&self, i: usize) -> &str {
        self.record.get(i).unwrap_or("")
    }

    fn bad(&self, i: usize, column: &'static str, expected: &'static str) -> CsvError {
        CsvError::BadNumber {
            path: self.path.to_owned(),
            line: self.line,
            column,
            value: self.cell(i).to_owned(),
            expected,
        }
    }

    /// An unsigned integer; `None` for an empty cell.
    fn uint(&self, i: usize, column: &'static str) -> Result<Option<u64>, CsvError> {
        let text = self.cell(i);
        if text.is_empty() {
            return Ok(None);
        }
        text.parse::<u64>()
            .map(Some)
            .map_err(|_| self.bad(i, column, "an unsigned integer"))
    }

    fn seconds_as_ns(&self, i: usize, column: &'static str) -> Result<u64, CsvError> {
        let expected = "a time in seconds (finite, ≥ 0)";
        let t: f64 = self
            .cell(i)
            .parse()
            .map_err(|_| self.bad(i, column, expected))?;
        let ns = (t * 1e9).round();
        // u64::MAX as f64 rounds up to 2^64, which does not fit: stay strictly below.
        if !(ns.is_finite() && ns >= 0.0 && ns < u64::MAX as f64) {
            return Err(self.bad(i, column, expected));
        }
        Ok(ns as u64)
    }

    /// Numbers that must be there (NaN allowed: the filter rejects and counts such samples).
    fn required3(&self, idx: [usize; 3], names: [&'static str; 3]) -> Result<[f64; 3], CsvError> {
        let mut out = [0.0; 3];
        for k in 0..3 {
            out[k] = self
                .cell(idx[k])
                .parse()
                .map_err(|_| self.bad(idx[k], names[k], "a number"))?;
        }
        Ok(out)
    }

    /// Numbers that may be absent: an empty cell reads as NaN.
    fn optional<const N: usize>(
        &self,
        idx: [usize; N],
        names: [&'static str; N],
    ) -> Result<[f64; N], CsvError> {
        let mut out = [f64::NAN; N];
        for k in 0..N {
            let text = self.cell(idx[k]);
            if !text.is_empty() {
                out[k] = text
                    .parse()
                    .map_err(|_| self.bad(idx[k], names[k], "a number, NaN or empty"))?;
            }
        }
        Ok(out)
    }
}

type CsvWriter = csv::Writer<BufWriter<File>>;

/// Creates `path` and writes its header row.
fn create_with_header(path: &Path, header: &[&str]) -> Result<CsvWriter, CsvError> {
    let file = File::create(path).map_err(|source| CsvError::Io {
        op: "create",
        path: path.to_owned(),
        source,
    })?;
    let mut w = csv::WriterBuilder::new().from_writer(BufWriter::with_capacity(1 << 20, file));
    w.write_record(header).map_err(|source| CsvError::Format {
        path: path.to_owned(),
        source,
    })?;
    Ok(w)
}

fn finish(writer: CsvWriter, path: &Path) -> Result<(), CsvError> {
    let io = |source| CsvError::Io {
        op: "write",
        path: path.to_owned(),
        source,
    };
    let mut inner = writer.into_inner().map_err(|e| io(e.into_error()))?;
    inner.flush().map_err(io)
}

/// Writes the cells of one row straight into the CSV writer: numbers in their shortest
/// round-trip form (`ryu`, `itoa`), no allocation per cell.
struct RowWriter<'a> {
    w: &'a mut CsvWriter,
    path: &'a Path,
    float: ryu::Buffer,
    int: itoa::Buffer,
}

impl RowWriter<'_> {
    fn err(&self, source: csv::Error) -> CsvError {
        CsvError::Format {
            path: self.path.to_owned(),
            source,
        }
    }

    fn float(&mut self, v: f64) -> Result<(), CsvError> {
        let text = self.float.format(v);
        self.w.write_field(text).map_err(|e| CsvError::Format {
            path: self.path.to_owned(),
            source: e,
        })
    }

    fn floats(&mut self, v: &[f64]) -> Result<(), CsvError> {
        v.iter().try_for_each(|x| self.float(*x))
    }

    /// `v` when `valid`, else NaN (the column exists because another row has a value).
    fn floats_or_nan(&mut self, valid: bool, v: &[f64]) -> Result<(), CsvError> {
        v.iter()
            .try_for_each(|x| self.float(if valid { *x } else { f64::NAN }))
    }

    fn uint(&mut self, v: u64) -> Result<(), CsvError> {
        let text = self.int.format(v);
        self.w.write_field(text).map_err(|e| CsvError::Format {
            path: self.path.to_owned(),
            source: e,
        })
    }

    fn empty(&mut self, n: usize) -> Result<(), CsvError> {
        for _ in 0..n {
            self.w.write_field("").map_err(|e| self.err(e))?;
        }
        Ok(())
    }

    fn end(&mut self) -> Result<(), CsvError> {
        self.w.write_record(None::<&[u8]>).map_err(|e| self.err(e))
    }

    fn estimate(&mut self, a: &Attitude) -> Result<(), CsvError> {
        self.floats(&a.q)?;
        self.floats(&a.rpy_rad.map(f64::to_degrees))?;
        self.floats(&a.gyro_bias_radps)?;
        self.uint(a.status.bits().into())
    }
}

/// Writes every sample as a row with the input columns (mag, reference, temperature and status
/// word only when some sample has them; NaN or empty where one does not) and, when `estimate`
/// gives one for a sample, the estimate in `est_…` columns.
pub fn write_samples_csv(
    path: &Path,
    samples: &[ImuSample],
    estimate: &dyn Fn(&ImuSample) -> Option<Attitude>,
) -> Result<(), CsvError> {
    let mut columns = SampleColumns::default();
    for s in samples {
        columns.include(s);
    }
    columns.estimate = samples.iter().any(|s| estimate(s).is_some());
    let mut w = SamplesCsvWriter::create(path, columns)?;
    for s in samples {
        w.write(s, estimate(s).as_ref())?;
    }
    w.finish()
}

/// Which optional columns a sample file has.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SampleColumns {
    /// `mag_x mag_y mag_z`.
    pub mag: bool,
    /// `q_w … q_z` (the reference).
    pub reference: bool,
    /// `temperature_c`.
    pub temperature: bool,
    /// `status_word`.
    pub status: bool,
    /// `movement` (0 for [`SampleFlags::UNSCORED`] samples, else 1).
    pub movement: bool,
    /// The `est_…` columns.
    pub estimate: bool,
    /// `t_host_measured_ns` (the measurement time on the host's monotonic clock).
    pub measured: bool,
    /// How the recording host's realtime clock stood to its monotonic one: with `measured`,
    /// adds `t_measured_unix_ns` (the measurement time on the realtime clock).
    pub realtime_minus_monotonic_ns: Option<i64>,
}

impl SampleColumns {
    /// Adds the columns sample `s` needs.
    pub fn include(&mut self, s: &ImuSample) {
        self.measured |= s.t_host_measured_ns != 0;
        self.mag |= s.has(SampleFlags::MAG);
        self.reference |= s.has(SampleFlags::REFERENCE);
        self.temperature |= s.has(SampleFlags::TEMPERATURE);
        self.status |= s.has(SampleFlags::STATUS);
        self.movement |= s.has(SampleFlags::UNSCORED);
    }
}

/// Writes a sample file as [`write_samples_csv`] does, a row at a time, with the columns
/// decided up front (so a long recording is exported in bounded memory).
pub struct SamplesCsvWriter {
    w: CsvWriter,
    path: PathBuf,
    columns: SampleColumns,
    float: ryu::Buffer,
    int: itoa::Buffer,
}

impl std::fmt::Debug for SamplesCsvWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SamplesCsvWriter")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl SamplesCsvWriter {
    /// Creates (or truncates) `path` and writes the header row of `columns`.
    pub fn create(path: &Path, columns: SampleColumns) -> Result<Self, CsvError> {
        let mut header: Vec<&str> = vec!["seq", "t_ns", "t_s", "t_host_ns"];
        header.extend(GYR);
        header.extend(ACC);
        if columns.mag {
            header.extend(MAG);
        }
        if columns.reference {
            header.extend(Q);
        }
        if columns.temperature {
            header.push("temperature_c");
        }
        if columns.status {
            header.push("status_word");
        }
        if columns.movement {
            header.push("movement");
        }
        // After the columns files had before they existed, so that those stay where they were.
        if columns.measured {
            header.push("t_host_measured_ns");
            header.push("time_unsynced");
            if columns.realtime_minus_monotonic_ns.is_some() {
                header.push("t_measured_unix_ns");
            }
        }
        if columns.estimate {
            header.extend(EST_Q);
            header.extend(EST_RPY_DEG);
            header.extend(EST_BIAS);
            header.push("est_status");
        }
        Ok(Self {
            w: create_with_header(path, &header)?,
            path: path.to_owned(),
            columns,
            float: ryu::Buffer::new(),
            int: itoa::Buffer::new(),
        })
    }

    /// Writes the row of sample `s`, with its estimate (when the file has estimate columns).
    pub fn write(&mut self, s: &ImuSample, estimate: Option<&Attitude>) -> Result<(), CsvError> {
        let c = self.columns;
        let mut row = RowWriter {
            w: &mut self.w,
            path: &self.path,
            float: std::mem::take(&mut self.float),
            int: std::mem::take(&mut self.int),
        };
        row.uint(s.seq)?;
        row.uint(s.t_device_ns)?;
        row.float(s.t_device_ns as f64 * 1e-9)?;
        row.uint(s.t_host_ns)?;
        row.floats(&s.gyro_radps)?;
        row.floats(&s.acc_mps2)?;
        if c.mag {
            row.floats_or_nan(s.has(SampleFlags::MAG), &s.mag_au)?;
        }
        if c.reference {
            row.floats_or_nan(s.has(SampleFlags::REFERENCE), &s.reference_q)?;
        }
        if c.temperature {
            row.floats_or_nan(s.has(SampleFlags::TEMPERATURE), &[s.temperature_c])?;
        }
        if c.status {
            if s.has(SampleFlags::STATUS) {
                row.uint(s.status_word.into())?;
            } else {
                row.empty(1)?;
            }
        }
        if c.movement {
            row.uint(u64::from(!s.has(SampleFlags::UNSCORED)))?;
        }
        if c.measured {
            row.uint(s.t_host_measured_ns)?;
            row.uint(u64::from(s.has(SampleFlags::TIME_UNSYNCED)))?;
            if let Some(offset) = c.realtime_minus_monotonic_ns {
                row.uint(crate::cdr::measured_realtime_ns(s, offset).unwrap_or(0))?;
            }
        }
        if c.estimate {
            match estimate {
                Some(a) => row.estimate(a)?,
                None => row.empty(11)?,
            }
        }
        row.end()?;
        (self.float, self.int) = (row.float, row.int);
        Ok(())
    }

    /// Writes what is buffered and closes the file.
    pub fn finish(self) -> Result<(), CsvError> {
        finish(self.w, &self.path)
    }
}

/// Writes estimates only: `seq t_ns t_s q_w q_x q_y q_z roll_deg pitch_deg yaw_deg
/// bias_x_radps bias_y_radps bias_z_radps status` (the quaternion here is the estimate).
pub fn write_attitudes_csv(path: &Path, attitudes: &[Attitude]) -> Result<(), CsvError> {
    let mut w = EstimateCsvWriter::create(path)?;
    w.write(attitudes)?;
    w.finish()
}

/// Writes an estimate file as [`write_attitudes_csv`] does, a batch of rows at a time, so that
/// estimates can be written while they are computed.
///
/// Rows are formatted by hand into a reused buffer (the cells are numbers, which never need
/// quoting), then written in large blocks: the bytes the csv crate would write, faster.
pub struct EstimateCsvWriter {
    file: File,
    path: PathBuf,
    rows: Vec<u8>,
    float: ryu::Buffer,
    int: itoa::Buffer,
}

impl std::fmt::Debug for EstimateCsvWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EstimateCsvWriter")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

/// Formatted rows are written out once they hold this many bytes.
const ESTIMATE_BLOCK_BYTES: usize = 1 << 20;

impl EstimateCsvWriter {
    /// Creates (or truncates) `path` and writes the header row.
    pub fn create(path: &Path) -> Result<Self, CsvError> {
        let file = File::create(path).map_err(|source| CsvError::Io {
            op: "create",
            path: path.to_owned(),
            source,
        })?;
        let mut header: Vec<&str> = vec!["seq", "t_ns", "t_s"];
        header.extend(Q);
        header.extend(RPY_DEG);
        header.extend(BIAS);
        header.push("status");
        let mut rows = Vec::with_capacity(ESTIMATE_BLOCK_BYTES + 4096);
        rows.extend_from_slice(header.join(",").as_bytes());
        rows.push(b'\n');
        Ok(Self {
            file,
            path: path.to_owned(),
            rows,
            float: ryu::Buffer::new(),
            int: itoa::Buffer::new(),
        })
    }

    /// Appends one row per attitude.
    pub fn write(&mut self, attitudes: &[Attitude]) -> Result<(), CsvError> {
        for a in attitudes {
            self.uint(a.seq);
            self.uint(a.t_device_ns);
            self.float(a.t_device_ns as f64 * 1e-9);
            for v in a.q {
                self.float(v);
            }
            for v in a.rpy_rad.map(f64::to_degrees) {
                self.float(v);
            }
            for v in a.gyro_bias_radps {
                self.float(v);
            }
            self.rows
                .extend_from_slice(self.int.format(u64::from(a.status.bits())).as_bytes());
            self.rows.push(b'\n');
            if self.rows.len() >= ESTIMATE_BLOCK_BYTES {
                self.write_out()?;
            }
        }
        Ok(())
    }

    fn uint(&mut self, v: u64) {
        self.rows.extend_from_slice(self.int.format(v).as_bytes());
        self.rows.push(b',');
    }

    fn float(&mut self, v: f64) {
        self.rows.extend_from_slice(self.float.format(v).as_bytes());
        self.rows.push(b',');
    }

    fn write_out(&mut self) -> Result<(), CsvError> {
        self.file
            .write_all(&self.rows)
            .map_err(|source| CsvError::Io {
                op: "write",
                path: self.path.clone(),
                source,
            })?;
        self.rows.clear();
        Ok(())
    }

    /// Writes what is left and closes the file.
    pub fn finish(mut self) -> Result<(), CsvError> {
        self.write_out()?;
        self.file.flush().map_err(|source| CsvError::Io {
            op: "write",
            path: self.path.clone(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The estimate writer as it was, on the csv crate: the reference for the hand-made
    /// [`EstimateCsvWriter`].
    fn write_attitudes_csv_with_csv_crate(
        path: &Path,
        attitudes: &[Attitude],
    ) -> Result<(), CsvError> {
        let mut header: Vec<&str> = vec!["seq", "t_ns", "t_s"];
        header.extend(Q);
        header.extend(RPY_DEG);
        header.extend(BIAS);
        header.push("status");
        let mut w = create_with_header(path, &header)?;
        let mut row = RowWriter {
            w: &mut w,
            path,
            float: ryu::Buffer::new(),
            int: itoa::Buffer::new(),
        };
        for a in attitudes {
            row.uint(a.seq)?;
            row.uint(a.t_device_ns)?;
            row.float(a.t_device_ns as f64 * 1e-9)?;
            row.estimate(a)?;
            row.end()?;
        }
        finish(w, path)
    }
    use proptest::prelude::*;

    fn read(text: &str) -> Result<CsvData, CsvError> {
        read_csv_from(text.as_bytes(), Path::new("in.csv"))
    }

    const HEADER: &str = "t_s,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z";

    #[test]
    fn a_megabyte_header_is_named_in_the_error_not_echoed() {
        let long = "x".repeat(1 << 20);
        let many: Vec<String> = (0..5000).map(|i| format!("c{i}")).collect();
        for header in [long, many.join(",")] {
            let err = read(&format!("{header}\n1,2\n")).unwrap_err().to_string();
            assert!(err.len() < 2000, "{} bytes: {}", err.len(), &err[..200]);
            assert!(err.contains("no column"), "{err}");
        }
    }

    #[test]
    fn columns_are_found_by_name_in_any_order_and_others_are_ignored() {
        let d = read(
            " ACC_Z , note, gyr_y,t_ns,acc_x,gyr_x,acc_y,gyr_z\n\
             9.8,hello,0.2,1500,0.1,0.3,0.4,0.5\n",
        )
        .unwrap();
        let s = d.samples[0];
        assert_eq!(s.t_device_ns, 1500);
        assert_eq!(s.gyro_radps, [0.3, 0.2, 0.5]);
        assert_eq!(s.acc_mps2, [0.1, 0.4, 9.8]);
        assert_eq!(s.seq, 0);
        assert!(!s.has(SampleFlags::REFERENCE) && !s.has(SampleFlags::MAG));
    }

    #[test]
    fn t_s_becomes_nanoseconds_and_t_ns_wins_over_it() {
        let d = read(&format!(
            "{HEADER}\n1.5,0,0,0,0,0,9.8\n0.000000001,0,0,0,0,0,9.8\n"
        ))
        .unwrap();
        assert_eq!(d.samples[0].t_device_ns, 1_500_000_000);
        assert_eq!(d.samples[1].t_device_ns, 1);
        assert_eq!(d.samples[1].seq, 1);
        let d = read(&format!("t_ns,{HEADER}\n7,99,0,0,0,0,0,9.8\n")).unwrap();
        assert_eq!(d.samples[0].t_device_ns, 7);
    }

    #[test]
    fn a_missing_column_is_named_with_the_columns_found() {
        let err =
            read("t_s,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z\n0,0,0,0,0,0,9.8\n").unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, CsvError::MissingColumn { .. }));
        assert!(msg.contains("`gyr_x`") && msg.contains("`gyro_x`"), "{msg}");
        let err = read("time,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z\n0,0,0,0,0,0,9.8\n").unwrap_err();
        assert!(err.to_string().contains("`t_s` or `t_ns`"), "{err}");
        assert!(err.to_string().contains("`time`"), "{err}");
    }

    #[test]
    fn a_partial_group_names_the_missing_member() {
        let err = read(&format!("{HEADER},q_w,q_x,q_y\n0,0,0,0,0,0,9.8,1,0,0\n")).unwrap_err();
        assert!(err.to_string().contains("`q_z`"), "{err}");
        let err = read("t_s,gyr_x,gyr_y,gyr_z\n0,0,0,0\n").unwrap_err();
        assert!(err.to_string().contains("`acc_x`"), "{err}");
    }

    #[test]
    fn a_bad_number_names_line_column_and_value() {
        let err = read(&format!(
            "{HEADER}\n0,0,0,0,0,0,9.8\n0.01,0,zero,0,0,0,9.8\n"
        ))
        .unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("line 3") && msg.contains("gyr_y") && msg.contains("\"zero\""),
            "{msg}"
        );
        let err = read(&format!("{HEADER}\n-1,0,0,0,0,0,9.8\n")).unwrap_err();
        assert!(err.to_string().contains("t_s"), "{err}");
        let err = read(&format!("{HEADER}\n0,0,0,,0,0,9.8\n")).unwrap_err();
        assert!(err.to_string().contains("gyr_z"), "{err}");
    }

    #[test]
    fn nan_or_empty_reference_means_no_reference() {
        let d = read(&format!(
            "{HEADER},q_w,q_x,q_y,q_z\n0,0,0,0,0,0,9.8,1,0,0,0\n0.01,0,0,0,0,0,9.8,NaN,NaN,NaN,NaN\n0.02,0,0,0,0,0,9.8,,,,\n"
        ))
        .unwrap();
        let refs: Vec<bool> = d
            .samples
            .iter()
            .map(|s| s.has(SampleFlags::REFERENCE))
            .collect();
        assert_eq!(refs, [true, false, false]);
    }

    #[test]
    fn empty_files_and_header_only_files_are_refused() {
        assert!(matches!(read(""), Err(CsvError::Empty { .. })));
        let err = read(&format!("{HEADER}\n")).unwrap_err();
        assert!(err.to_string().contains("no data rows"), "{err}");
    }

    #[test]
    fn a_ragged_row_is_a_format_error_not_a_panic() {
        let err = read(&format!("{HEADER}\n0,0,0\n")).unwrap_err();
        assert!(matches!(err, CsvError::Format { .. }), "{err}");
    }

    #[test]
    fn an_estimate_file_reads_as_attitudes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("est.csv");
        let a = Attitude {
            seq: 4,
            t_device_ns: 123,
            q: shared::frames::quat_from_rpy([0.1, -0.2, 0.3]),
            rpy_rad: [0.1, -0.2, 0.3],
            gyro_bias_radps: [1e-3, 0.0, -2e-3],
            status: AttitudeStatus::NO_ACC_UPDATE,
            ..Attitude::default()
        };
        write_attitudes_csv(&path, &[a]).unwrap();
        let d = read_csv(&path).unwrap();
        assert!(d.samples.is_empty());
        let b = d.attitudes[0];
        assert_eq!(
            (b.seq, b.t_device_ns, b.q, b.status.bits()),
            (4, 123, a.q, 8)
        );
        assert_eq!(b.gyro_bias_radps, a.gyro_bias_radps);
        for k in 0..3 {
            assert!((b.rpy_rad[k] - a.rpy_rad[k]).abs() < 1e-15);
        }
    }

    fn finite() -> impl Strategy<Value = f64> {
        prop_oneof![
            -1e6..1e6f64,
            Just(0.0),
            Just(-0.0),
            any::<f64>().prop_filter("finite", |v| v.is_finite())
        ]
    }

    prop_compose! {
        fn sample()(
            seq in any::<u64>(),
            t_device_ns in any::<u64>(),
            t_host_ns in any::<u64>(),
            acc in [finite(), finite(), finite()],
            gyro in [finite(), finite(), finite()],
            mag in proptest::option::of([finite(), finite(), finite()]),
            reference in proptest::option::of([finite(), finite(), finite(), finite()]),
            temperature in proptest::option::of(finite()),
            status in proptest::option::of(any::<u32>()),
        ) -> ImuSample {
            let mut s = ImuSample {
                seq, t_device_ns, t_host_ns, acc_mps2: acc, gyro_radps: gyro,
                flags: SampleFlags::ACC | SampleFlags::GYRO, ..ImuSample::default()
            };
            if let Some(m) = mag { s.mag_au = m; s.flags |= SampleFlags::MAG; }
            if let Some(q) = reference { s.reference_q = q; s.flags |= SampleFlags::REFERENCE; }
            if let Some(t) = temperature { s.temperature_c = t; s.flags |= SampleFlags::TEMPERATURE; }
            if let Some(w) = status { s.status_word = w; s.flags |= SampleFlags::STATUS; }
            s
        }
    }

    fn bits(s: &ImuSample) -> Vec<u64> {
        let mut v = vec![s.seq, s.t_device_ns, s.t_host_ns, u64::from(s.flags.bits())];
        v.extend(s.acc_mps2.iter().chain(&s.gyro_radps).map(|x| x.to_bits()));
        if s.has(SampleFlags::MAG) {
            v.extend(s.mag_au.iter().map(|x| x.to_bits()));
        }
        if s.has(SampleFlags::REFERENCE) {
            v.extend(s.reference_q.iter().map(|x| x.to_bits()));
        }
        if s.has(SampleFlags::TEMPERATURE) {
            v.push(s.temperature_c.to_bits());
        }
        if s.has(SampleFlags::STATUS) {
            v.push(u64::from(s.status_word));
        }
        v
    }

    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            finite(),
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(f64::MIN_POSITIVE / 3.0),
            Just(1e300),
        ]
    }

    prop_compose! {
        fn attitude()(
            seq in any::<u64>(),
            t_device_ns in any::<u64>(),
            q in [any_f64(), any_f64(), any_f64(), any_f64()],
            rpy in [any_f64(), any_f64(), any_f64()],
            bias in [any_f64(), any_f64(), any_f64()],
            status in any::<u32>().prop_map(AttitudeStatus::from_bits_retain),
        ) -> Attitude {
            Attitude { seq, t_device_ns, q, rpy_rad: rpy, gyro_bias_radps: bias, status,
                ..Attitude::default() }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn the_streamed_estimate_writer_writes_the_csv_crates_bytes(
            attitudes in proptest::collection::vec(attitude(), 0..60),
            split in 0usize..60,
        ) {
            let dir = tempfile::tempdir().unwrap();
            let (fast, reference) = (dir.path().join("fast.csv"), dir.path().join("ref.csv"));
            // In two batches, as a streamed fuse hands them over.
            let (a, b) = attitudes.split_at(split.min(attitudes.len()));
            let mut w = EstimateCsvWriter::create(&fast).unwrap();
            w.write(a).unwrap();
            w.write(b).unwrap();
            w.finish().unwrap();
            write_attitudes_csv_with_csv_crate(&reference, &attitudes).unwrap();
            prop_assert_eq!(std::fs::read(&fast).unwrap(), std::fs::read(&reference).unwrap());
        }

        #[test]
        fn samples_survive_a_csv_round_trip_bit_for_bit(samples in proptest::collection::vec(sample(), 1..40)) {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("rt.csv");
            write_samples_csv(&path, &samples, &|_| None).unwrap();
            let back = read_csv(&path).unwrap();
            prop_assert!(back.attitudes.is_empty());
            prop_assert_eq!(back.samples.len(), samples.len());
            for (a, b) in samples.iter().zip(&back.samples) {
                prop_assert_eq!(bits(a), bits(b));
            }
        }
    }
}
