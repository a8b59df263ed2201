//! A ULog read into the topics an import needs, as columns of numbers.
//!
//! The bytes are parsed by `yule_log` (the ULog specification's every message type, nested
//! formats, appended data); this module keeps what the import uses: the data of the wanted
//! topics flattened the way pyulog names them (`gyro_rad[0]`, `nested.field`), the parameters,
//! the information messages, and where the logger dropped data.

use std::cell::Cell;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::rc::Rc;

use yule_log::builder::ULogParserBuilder;
use yule_log::errors::ULogError;
use yule_log::model::inst::{FieldValue, Format, ParameterValue};
use yule_log::model::msg::UlogMessage;

/// The largest ULog read, bytes: a day of a flight controller's default logging is a few GB.
pub const MOST_ULOG_BYTES: u64 = 16 << 30;

/// One instance of one topic: its fields' names and a row of values per message.
#[derive(Clone, Debug, PartialEq)]
pub struct Topic {
    /// The topic's name (`sensor_combined`).
    pub name: String,
    /// Which instance of it (`multi_id`).
    pub multi_id: u8,
    /// The names of the flattened fields, `timestamp` first.
    pub columns: Vec<String>,
    /// One row per message, in the order logged.
    pub rows: Vec<Vec<f64>>,
}

impl Topic {
    /// The index of the column `name`, when the topic has one.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// The values of column `name` in every row.
    pub fn values(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.column(name)?;
        Some(self.rows.iter().map(|r| r[i]).collect())
    }
}

/// Where the logger lost data: after the message stamped `after_us`, for `duration_ms`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dropout {
    /// The stamp of the last data message before it, microseconds.
    pub after_us: u64,
    /// How long the logger says it dropped, milliseconds.
    pub duration_ms: u16,
}

/// What an import takes from a ULog.
#[derive(Clone, Debug, PartialEq)]
pub struct Ulog {
    /// The file read.
    pub path: PathBuf,
    /// Its header's stamp: when logging began, microseconds of the flight controller's clock.
    pub start_us: u64,
    /// The wanted topics that the log holds, each instance apart.
    pub topics: Vec<Topic>,
    /// The parameters as they were when logging began (later changes are not applied).
    pub parameters: BTreeMap<String, f64>,
    /// The information messages that hold text (`sys_name`, `ver_sw`, `ver_hw`).
    pub info: BTreeMap<String, String>,
    /// Where the logger dropped data.
    pub dropouts: Vec<Dropout>,
    /// Data messages read, of every topic.
    pub data_messages: usize,
    /// Where the file ends inside a message (a log cut while it was written), when it does;
    /// only the whole messages before it are read.
    pub cut_at_byte: Option<u64>,
}

impl Ulog {
    /// The instance `multi_id` of topic `name`.
    pub fn topic(&self, name: &str, multi_id: u8) -> Option<&Topic> {
        self.topics
            .iter()
            .find(|t| t.name == name && t.multi_id == multi_id)
    }
}

/// Why a ULog could not be read.
#[derive(Debug, thiserror::Error)]
pub enum UlogError {
    /// The file could not be opened or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a ULog, or its content contradicts the specification.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong, and where.
        message: String,
    },
}

/// Counts the bytes the parser has taken, so that an error can say where it stopped.
struct CountingReader<R> {
    inner: R,
    taken: Rc<Cell<u64>>,
}

impl<R: Read> Read for CountingReader<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.taken.set(self.taken.get() + n as u64);
        Ok(n)
    }
}

/// Read the topics named in `wanted` (every instance of each) from the ULog at `path`.
pub fn read(path: &Path, wanted: &[&str]) -> Result<Ulog, UlogError> {
    let invalid = |message: String| UlogError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let io = |source| UlogError::Io {
        path: path.to_path_buf(),
        source,
    };
    vanspr_files::require_regular(path).map_err(io)?;
    let file = std::fs::File::open(path).map_err(io)?;
    let size = file.metadata().map_err(io)?.len();
    if size > MOST_ULOG_BYTES {
        return Err(invalid(format!(
            "{size} bytes, more than the {MOST_ULOG_BYTES} a ULog of one flight holds"
        )));
    }
    let framing = frame(path, size).map_err(io)?;
    let taken = Rc::new(Cell::new(0u64));
    // The parser sees only whole messages: yule_log decodes a message cut by the end of the
    // file as if its missing bytes were there.
    let reader = std::io::BufReader::new(CountingReader {
        inner: file.take(framing.whole_bytes),
        taken: Rc::clone(&taken),
    });
    let parser = ULogParserBuilder::new(reader)
        .include_header(true)
        .include_timestamp(false)
        .set_subscription_allow_list(wanted.iter().map(|s| s.to_string()))
        .build()
        .map_err(|e| invalid(parse_error_text(&e, 0, size)))?;

    let mut ulog = Ulog {
        path: path.to_path_buf(),
        start_us: 0,
        topics: Vec::new(),
        parameters: BTreeMap::new(),
        info: BTreeMap::new(),
        dropouts: Vec::new(),
        data_messages: 0,
        cut_at_byte: framing.cut_at_byte,
    };
    // msg_id -> index into ulog.topics
    let mut subscriptions: BTreeMap<u16, usize> = BTreeMap::new();
    let mut last_stamp_us = 0u64;
    for message in parser {
        let message = message.map_err(|e| invalid(parse_error_text(&e, taken.get(), size)))?;
        match message {
            UlogMessage::Header(header) => ulog.start_us = header.timestamp,
            UlogMessage::AddSubscription(sub) => {
                if !wanted.contains(&sub.message_name.as_str()) {
                    continue;
                }
                let index = match ulog
                    .topics
                    .iter()
                    .position(|t| t.name == sub.message_name && t.multi_id == sub.multi_id)
                {
                    Some(i) => i,
                    None => {
                        ulog.topics.push(Topic {
                            name: sub.message_name.clone(),
                            multi_id: sub.multi_id,
                            columns: Vec::new(),
                            rows: Vec::new(),
                        });
                        ulog.topics.len() - 1
                    }
                };
                subscriptions.insert(sub.msg_id, index);
            }
            UlogMessage::LoggedData(data) => {
                ulog.data_messages += 1;
                last_stamp_us = last_stamp_us.max(data.timestamp);
                let Some(&index) = subscriptions.get(&data.msg_id) else {
                    continue;
                };
                let topic = &mut ulog.topics[index];
                let mut columns = vec!["timestamp".to_string()];
                let mut row = vec![data.timestamp as f64];
                flatten(&data.data, "", &mut columns, &mut row);
                if topic.columns.is_empty() {
                    topic.columns = columns;
                } else if topic.columns != columns {
                    return Err(invalid(format!(
                        "topic {} instance {} changes its fields within the log",
                        topic.name, topic.multi_id
                    )));
                }
                topic.rows.push(row);
            }
            UlogMessage::Parameter(p) => {
                let value = match p.value {
                    ParameterValue::INT32(v) => f64::from(v),
                    // The decimal a person set (0.015), not the float nearest it widened.
                    ParameterValue::FLOAT(v) => v.to_string().parse().unwrap_or(f64::from(v)),
                };
                ulog.parameters.entry(p.key.clone()).or_insert(value);
            }
            UlogMessage::Info(info) => {
                if let FieldValue::ArrayChar(chars) = &info.value {
                    let text: String = chars.iter().map(|c| c.0 as char).collect();
                    ulog.info.insert(info.key.clone(), text);
                }
            }
            UlogMessage::DropoutMark(dropout) => ulog.dropouts.push(Dropout {
                after_us: last_stamp_us,
                // yule_log keeps the duration private and shows it as its number.
                duration_ms: dropout.to_string().parse().unwrap_or(0),
            }),
            _ => {}
        }
    }
    // A subscription that logged nothing is a topic the log does not hold.
    ulog.topics.retain(|t| !t.rows.is_empty());
    Ok(ulog)
}

/// Where a ULog's whole messages end.
struct Framing {
    /// The bytes up to the end of the last whole message (or to the first appended-data
    /// offset, after which a crash dump follows).
    whole_bytes: u64,
    /// Where the file ends inside a message, when it does.
    cut_at_byte: Option<u64>,
}

/// The ULog header's size, and the flag-bits message's type and least payload.
const HEADER_BYTES: u64 = 16;
const FLAG_BITS_TYPE: u8 = b'B';
const FLAG_BITS_PAYLOAD: usize = 40;

/// Walk the message headers (2 bytes of size, 1 of type) of the ULog at `path` without
/// decoding them, to find where its whole messages end.
fn frame(path: &Path, size: u64) -> std::io::Result<Framing> {
    use std::io::{BufReader, Seek, SeekFrom};
    let mut reader = BufReader::new(std::fs::File::open(path)?);
    let mut at = HEADER_BYTES.min(size);
    reader.seek(SeekFrom::Start(at))?;
    let mut limit = size;
    let mut first = true;
    while at < limit {
        let mut header = [0u8; 3];
        if limit - at < 3 {
            return Ok(Framing {
                whole_bytes: at,
                cut_at_byte: (limit == size).then_some(at),
            });
        }
        reader.read_exact(&mut header)?;
        let payload = u64::from(u16::from_le_bytes([header[0], header[1]]));
        if at + 3 + payload > limit {
            return Ok(Framing {
                whole_bytes: at,
                cut_at_byte: (limit == size).then_some(at),
            });
        }
        if first && header[2] == FLAG_BITS_TYPE && payload as usize >= FLAG_BITS_PAYLOAD {
            let mut bits = [0u8; FLAG_BITS_PAYLOAD];
            reader.read_exact(&mut bits)?;
            reader.seek_relative(payload as i64 - FLAG_BITS_PAYLOAD as i64)?;
            let data_appended = bits[8] & 1 == 1;
            let offset = u64::from_le_bytes(bits[16..24].try_into().unwrap_or_default());
            if data_appended && offset > at && offset < limit {
                limit = offset;
            }
        } else {
            reader.seek_relative(payload as i64)?;
        }
        first = false;
        at += 3 + payload;
    }
    Ok(Framing {
        whole_bytes: at.min(limit),
        cut_at_byte: None,
    })
}

fn parse_error_text(error: &ULogError, at_byte: u64, size: u64) -> String {
    match error {
        ULogError::UnexpectedEndOfFile => format!(
            "the ULog ends inside a message at byte {at_byte} of {size}: the file is truncated (cut while it was written or copied)"
        ),
        ULogError::InvalidMagicBits => "not a ULog: the file does not begin with ULog's magic bytes".into(),
        ULogError::InvalidHeader => "not a ULog: its 16-byte header is incomplete".into(),
        other => format!("not a valid ULog near byte {at_byte} of {size}: {other}"),
    }
}

/// Append `format`'s fields to `columns` and `row` as pyulog names them: arrays by index,
/// nested formats by `parent.field`. Characters and booleans are numbers.
fn flatten(format: &Format, prefix: &str, columns: &mut Vec<String>, row: &mut Vec<f64>) {
    for field in &format.fields {
        let name = format!("{prefix}{}", field.name);
        let mut scalar = |value: f64, name: String| {
            columns.push(name);
            row.push(value);
        };
        macro_rules! array {
            ($values:expr) => {
                for (i, v) in $values.iter().enumerate() {
                    scalar(*v as f64, format!("{name}[{i}]"));
                }
            };
        }
        match &field.value {
            FieldValue::ScalarU8(v) => scalar(f64::from(*v), name),
            FieldValue::ScalarU16(v) => scalar(f64::from(*v), name),
            FieldValue::ScalarU32(v) => scalar(f64::from(*v), name),
            FieldValue::ScalarU64(v) => scalar(*v as f64, name),
            FieldValue::ScalarI8(v) => scalar(f64::from(*v), name),
            FieldValue::ScalarI16(v) => scalar(f64::from(*v), name),
            FieldValue::ScalarI32(v) => scalar(f64::from(*v), name),
            FieldValue::ScalarI64(v) => scalar(*v as f64, name),
            FieldValue::ScalarF32(v) => scalar(f64::from(*v), name),
            FieldValue::ScalarF64(v) => scalar(*v, name),
            FieldValue::ScalarBool(v) => scalar(f64::from(u8::from(*v)), name),
            FieldValue::ScalarChar(c) => scalar(f64::from(c.0), name),
            FieldValue::ScalarOther(nested) => flatten(nested, &format!("{name}."), columns, row),
            FieldValue::ArrayU8(v) => array!(v),
            FieldValue::ArrayU16(v) => array!(v),
            FieldValue::ArrayU32(v) => array!(v),
            FieldValue::ArrayU64(v) => array!(v),
            FieldValue::ArrayI8(v) => array!(v),
            FieldValue::ArrayI16(v) => array!(v),
            FieldValue::ArrayI32(v) => array!(v),
            FieldValue::ArrayI64(v) => array!(v),
            FieldValue::ArrayF32(v) => array!(v),
            FieldValue::ArrayF64(v) => array!(v),
            FieldValue::ArrayBool(v) => {
                for (i, b) in v.iter().enumerate() {
                    scalar(f64::from(u8::from(*b)), format!("{name}[{i}]"));
                }
            }
            FieldValue::ArrayChar(v) => {
                for (i, c) in v.iter().enumerate() {
                    scalar(f64::from(c.0), format!("{name}[{i}]"));
                }
            }
            FieldValue::ArrayOther(nested) => {
                for (i, n) in nested.iter().enumerate() {
                    flatten(n, &format!("{name}[{i}]."), columns, row);
                }
            }
        }
    }
}
