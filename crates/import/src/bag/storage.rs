//! The messages of a ROS 2 bag in either storage: MCAP (read by the `mcap` crate's streaming
//! reader, every record bounded) or rosbag2's sqlite3 (`rusqlite`, opened read-only).

use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

/// One message as the bag stored it.
pub struct BagMessage<'a> {
    /// Its topic.
    pub topic: &'a str,
    /// Its type (`sensor_msgs/msg/Imu`).
    pub msgtype: &'a str,
    /// Its serialization (`cdr`).
    pub encoding: &'a str,
    /// When the recorder logged it, ns.
    pub log_time_ns: i64,
    /// Its bytes.
    pub data: &'a [u8],
}

/// Which storage a bag file is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Storage {
    /// MCAP.
    Mcap,
    /// rosbag2's sqlite3 (`.db3`).
    Sqlite3,
}

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";

/// The largest record an MCAP may hold, bytes: a raw 4K colour frame is 25 MB.
const MOST_MCAP_RECORD_BYTES: usize = 256 << 20;

/// The storage files of `path`: the file itself, or a rosbag2 folder's `.mcap` or `.db3`
/// files in name order, each with its storage (told by its first bytes).
pub fn bag_files(path: &Path) -> Result<Vec<(PathBuf, Storage)>> {
    let candidates: Vec<PathBuf> = if path.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .with_context(|| format!("cannot read the bag folder {}", path.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| matches!(p.extension().and_then(|e| e.to_str()), Some("mcap" | "db3")))
            .collect();
        files.sort();
        if files.is_empty() {
            bail!(
                "{}: a folder with no .mcap or .db3 file in it is not a ROS 2 bag",
                path.display()
            );
        }
        files
    } else {
        vec![path.to_path_buf()]
    };
    candidates
        .into_iter()
        .map(|file| {
            vanspr_files::require_regular(&file)
                .with_context(|| format!("bag file {}", file.display()))?;
            let mut head = [0u8; 16];
            let read = std::fs::File::open(&file)
                .and_then(|mut f| f.read(&mut head))
                .with_context(|| format!("cannot read {}", file.display()))?;
            let storage = match &head[..read] {
                h if h.starts_with(MCAP_MAGIC) => Storage::Mcap,
                h if h.starts_with(SQLITE_MAGIC) => Storage::Sqlite3,
                _ => bail!(
                    "{}: neither MCAP nor SQLite (its first bytes are neither's magic)",
                    file.display()
                ),
            };
            Ok((file, storage))
        })
        .collect()
}

/// Call `visit` with every message of the bag file, in the order stored (MCAP) or of log time
/// (sqlite3).
pub fn for_each_message(
    file: &Path,
    storage: Storage,
    visit: &mut dyn FnMut(BagMessage<'_>) -> Result<()>,
) -> Result<()> {
    match storage {
        Storage::Mcap => mcap_messages(file, visit),
        Storage::Sqlite3 => sqlite_messages(file, visit),
    }
}

fn mcap_messages(file: &Path, visit: &mut dyn FnMut(BagMessage<'_>) -> Result<()>) -> Result<()> {
    use mcap::records::Record;
    use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
    use std::collections::HashMap;
    let mut input =
        std::fs::File::open(file).with_context(|| format!("cannot open {}", file.display()))?;
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default().with_record_length_limit(MOST_MCAP_RECORD_BYTES),
    );
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, (String, String, String)> = HashMap::new();
    while let Some(event) = reader.next_event() {
        let event = event.with_context(|| format!("{}: not a valid MCAP", file.display()))?;
        match event {
            LinearReadEvent::ReadRequest(need) => {
                let written = input
                    .read(reader.insert(need))
                    .with_context(|| format!("cannot read {}", file.display()))?;
                reader.notify_read(written);
            }
            LinearReadEvent::Record { opcode, data } => {
                let record = mcap::parse_record(opcode, data)
                    .with_context(|| format!("{}: a record does not parse", file.display()))?;
                match record {
                    Record::Schema { header, .. } => {
                        schemas.insert(header.id, header.name.clone());
                    }
                    Record::Channel(channel) => {
                        let msgtype = schemas.get(&channel.schema_id).cloned().unwrap_or_default();
                        channels.insert(
                            channel.id,
                            (
                                channel.topic.clone(),
                                msgtype,
                                channel.message_encoding.clone(),
                            ),
                        );
                    }
                    Record::Message { header, data } => {
                        let Some((topic, msgtype, encoding)) = channels.get(&header.channel_id)
                        else {
                            bail!(
                                "{}: a message on channel {} before that channel's record",
                                file.display(),
                                header.channel_id
                            );
                        };
                        visit(BagMessage {
                            topic,
                            msgtype,
                            encoding,
                            log_time_ns: i64::try_from(header.log_time).unwrap_or(i64::MAX),
                            data: &data,
                        })?;
                    }
                    _ => {}
                }
            }
        }
    }
    Ok(())
}

fn sqlite_messages(file: &Path, visit: &mut dyn FnMut(BagMessage<'_>) -> Result<()>) -> Result<()> {
    use rusqlite::{Connection, OpenFlags};
    let db = Connection::open_with_flags(
        file,
        OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .with_context(|| format!("cannot open {} as SQLite", file.display()))?;
    let not_a_bag =
        |e: rusqlite::Error| anyhow::anyhow!("{}: not a rosbag2 database ({e})", file.display());
    let mut topics = std::collections::HashMap::new();
    {
        let mut statement = db
            .prepare("SELECT id, name, type, serialization_format FROM topics")
            .map_err(not_a_bag)?;
        let rows = statement
            .query_map([], |row| {
                Ok((
                    row.get::<_, i64>(0)?,
                    (
                        row.get::<_, String>(1)?,
                        row.get::<_, String>(2)?,
                        row.get::<_, String>(3)?,
                    ),
                ))
            })
            .map_err(not_a_bag)?;
        for row in rows {
            let (id, topic) = row.map_err(not_a_bag)?;
            topics.insert(id, topic);
        }
    }
    let mut statement = db
        .prepare("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id")
        .map_err(not_a_bag)?;
    let mut rows = statement.query([]).map_err(not_a_bag)?;
    while let Some(row) = rows.next().map_err(not_a_bag)? {
        let topic_id: i64 = row.get(0).map_err(not_a_bag)?;
        let log_time_ns: i64 = row.get(1).map_err(not_a_bag)?;
        let data = row
            .get_ref(2)
            .map_err(not_a_bag)?
            .as_blob()
            .map_err(|e| not_a_bag(e.into()))?;
        let Some((topic, msgtype, encoding)) = topics.get(&topic_id) else {
            bail!(
                "{}: a message of topic {topic_id}, which the topics table does not hold",
                file.display()
            );
        };
        visit(BagMessage {
            topic,
            msgtype,
            encoding,
            log_time_ns,
            data,
        })?;
    }
    Ok(())
}
