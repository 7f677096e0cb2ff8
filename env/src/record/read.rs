//! Reading recordings back: every message, metadata record and attachment,
//! finished or crashed files alike (a linear scan that does not require the
//! end magic and stops at the first incomplete record).

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use super::METADATA_NAME;
use crate::error::{TpError, TpResult};

/// One message as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedMessage {
    /// Channel topic.
    pub topic: String,
    /// Schema name (`foxglove.RawImage`, `tightpack.Action`, ...).
    pub schema_name: String,
    /// Message encoding (`protobuf` or `json`).
    pub message_encoding: String,
    /// Sequence number (file order).
    pub sequence: u32,
    /// Log time (ns of simulation time).
    pub log_time_ns: u64,
    /// Publish time (ns; equal to the log time in tightpack recordings).
    pub publish_time_ns: u64,
    /// Encoded payload.
    pub data: Vec<u8>,
}

/// Schema as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredSchema {
    /// Schema name.
    pub name: String,
    /// Schema encoding (`protobuf` = a FileDescriptorSet, `jsonschema`).
    pub encoding: String,
    /// Schema data.
    pub data: Vec<u8>,
}

/// Everything a recording holds, in file order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RecordingContents {
    /// Metadata records by name (the recorder writes `tightpack`).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Attachments by name.
    pub attachments: BTreeMap<String, Vec<u8>>,
    /// Schemas by name.
    pub schemas: BTreeMap<String, StoredSchema>,
    /// All complete messages in file order.
    pub messages: Vec<RecordedMessage>,
    /// The file ends with its data-end record, summary section and footer
    /// (it was [`super::Recorder::finish`]ed).
    pub finished: bool,
    /// Reading stopped at a damaged or incomplete record (a crashed or
    /// truncated file); everything before it is in `messages`.
    pub truncated: bool,
    /// File size (bytes).
    pub bytes: u64,
}

fn io_err(path: &Path, e: impl fmt::Display) -> TpError {
    TpError::Io(format!("{}: {e}", path.display()))
}

/// Reads a recording. A crashed or truncated file is not an error: its
/// complete messages are returned and `finished` is false (a file cut
/// inside its magic, or empty, has none). A file that is not MCAP at all is
/// a [`TpError::Io`].
pub fn read_file(path: impl AsRef<Path>) -> TpResult<RecordingContents> {
    let path = path.as_ref();
    let buf = std::fs::read(path).map_err(|e| io_err(path, e))?;
    read_bytes(&buf).map_err(|e| io_err(path, e))
}

/// The largest record the reader accepts (bytes), inside a chunk or not.
/// Our largest record, a 640x480 point cloud, is under 10 MB. The mcap
/// crate's `ChunkFlattener` (0.26) sets no limit and allocates whatever
/// length a record claims before reading it: a corrupted length aborts the
/// process (issue 17's fuzzing found a claim of 2^57 bytes).
pub const MAX_RECORD_BYTES: usize = 1 << 30;

/// The records of an MCAP buffer, chunks decompressed and flattened, as
/// `mcap::read::ChunkFlattener` with `IgnoreEndMagic | ValidateChunkCrcs`
/// yields them, but with [`MAX_RECORD_BYTES`] as the record length limit.
struct Records<'a> {
    buf: &'a [u8],
    reader: mcap::sans_io::LinearReader,
}

impl<'a> Records<'a> {
    fn new(buf: &'a [u8]) -> Self {
        let opts = mcap::sans_io::LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(MAX_RECORD_BYTES);
        Self {
            buf,
            reader: mcap::sans_io::LinearReader::new_with_options(opts),
        }
    }
}

impl Iterator for Records<'_> {
    type Item = mcap::McapResult<mcap::records::Record<'static>>;

    fn next(&mut self) -> Option<Self::Item> {
        use mcap::sans_io::LinearReadEvent;
        while let Some(event) = self.reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let len = need.min(self.buf.len());
                    self.reader.insert(len).copy_from_slice(&self.buf[..len]);
                    self.reader.notify_read(len);
                    self.buf = &self.buf[len..];
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    return Some(mcap::parse_record(opcode, data).map(|r| r.into_owned()));
                }
                Err(e) => return Some(Err(e)),
            }
        }
        None
    }
}

/// Like [`read_file`] on an in-memory file.
pub fn read_bytes(buf: &[u8]) -> TpResult<RecordingContents> {
    use mcap::records::Record;
    if buf.len() < mcap::MAGIC.len() && mcap::MAGIC.starts_with(buf) {
        // killed before the writer finished the magic (an empty file
        // included): a recording with nothing in it yet (found by
        // `tightpack soak`'s kill test: SIGKILL just after a file opened)
        return Ok(RecordingContents {
            bytes: buf.len() as u64,
            truncated: true,
            ..Default::default()
        });
    }
    if buf.len() < mcap::MAGIC.len() || &buf[..mcap::MAGIC.len()] != mcap::MAGIC {
        return Err(TpError::Io("not an MCAP file (bad magic)".into()));
    }
    let mut out = RecordingContents {
        bytes: buf.len() as u64,
        ..Default::default()
    };
    let mut schemas: BTreeMap<u16, StoredSchema> = BTreeMap::new();
    let mut channels: BTreeMap<u16, (String, u16, String)> = BTreeMap::new();
    let reader = Records::new(buf);
    let mut data_end = false;
    for rec in reader {
        let rec = match rec {
            Ok(r) => r,
            Err(_) => {
                out.truncated = true;
                break;
            }
        };
        match rec {
            Record::Schema { header, data } => {
                let s = StoredSchema {
                    name: header.name.clone(),
                    encoding: header.encoding.clone(),
                    data: data.into_owned(),
                };
                out.schemas.insert(s.name.clone(), s.clone());
                schemas.insert(header.id, s);
            }
            Record::Channel(c) => {
                channels.insert(c.id, (c.topic, c.schema_id, c.message_encoding));
            }
            Record::Message { header, data } => {
                let Some((topic, schema_id, enc)) = channels.get(&header.channel_id) else {
                    out.truncated = true;
                    break;
                };
                let schema_name = schemas
                    .get(schema_id)
                    .map(|s| s.name.clone())
                    .unwrap_or_default();
                out.messages.push(RecordedMessage {
                    topic: topic.clone(),
                    schema_name,
                    message_encoding: enc.clone(),
                    sequence: header.sequence,
                    log_time_ns: header.log_time,
                    publish_time_ns: header.publish_time,
                    data: data.into_owned(),
                });
            }
            Record::Attachment { header, data, .. } => {
                out.attachments.insert(header.name, data.into_owned());
            }
            Record::Metadata(m) => {
                out.metadata.insert(m.name, m.metadata);
            }
            Record::DataEnd(_) => {
                data_end = true;
                break;
            }
            _ => {}
        }
    }
    out.finished = data_end && matches!(mcap::Summary::read(buf), Ok(Some(_)));
    Ok(out)
}

impl RecordingContents {
    /// The messages of one topic, in file order.
    pub fn topic<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a RecordedMessage> + 'a {
        self.messages.iter().filter(move |m| m.topic == topic)
    }

    /// The JSON messages of one topic with their log times (ns).
    pub fn json(&self, topic: &str) -> TpResult<Vec<(u64, serde_json::Value)>> {
        self.topic(topic)
            .map(|m| {
                if m.message_encoding != "json" {
                    return Err(TpError::Io(format!("{topic} is not a JSON channel")));
                }
                serde_json::from_slice(&m.data)
                    .map(|v| (m.log_time_ns, v))
                    .map_err(|e| TpError::Io(format!("{topic}: bad JSON: {e}")))
            })
            .collect()
    }

    /// The protobuf messages of one topic decoded as `M` (a
    /// `foxglove::messages` type) with their log times (ns).
    pub fn decode<M: prost::Message + Default>(&self, topic: &str) -> TpResult<Vec<(u64, M)>> {
        self.topic(topic)
            .map(|m| {
                if m.message_encoding != "protobuf" {
                    return Err(TpError::Io(format!("{topic} is not a protobuf channel")));
                }
                M::decode(m.data.as_slice())
                    .map(|v| (m.log_time_ns, v))
                    .map_err(|e| TpError::Io(format!("{topic}: bad protobuf: {e}")))
            })
            .collect()
    }

    /// The `tightpack` metadata record.
    pub fn meta(&self) -> TpResult<&BTreeMap<String, String>> {
        self.metadata
            .get(METADATA_NAME)
            .ok_or_else(|| TpError::NotFound(format!("metadata record `{METADATA_NAME}`")))
    }

    /// An attachment as UTF-8 text.
    pub fn attachment_text(&self, name: &str) -> TpResult<&str> {
        let data = self
            .attachments
            .get(name)
            .ok_or_else(|| TpError::NotFound(format!("attachment `{name}`")))?;
        std::str::from_utf8(data).map_err(|e| TpError::Io(format!("attachment {name}: {e}")))
    }
}

/// Per-channel figures of a [`FileSummary`].
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelSummary {
    /// Schema name.
    pub schema: String,
    /// Message encoding.
    pub encoding: String,
    /// Number of messages.
    pub messages: u64,
    /// Payload bytes (uncompressed).
    pub bytes: u64,
    /// First and last log time (ns).
    pub time_range_ns: (u64, u64),
}

/// What `tightpack replay FILE --summary` prints.
#[derive(Debug, Clone, PartialEq)]
pub struct FileSummary {
    /// The file.
    pub path: PathBuf,
    /// File size (bytes).
    pub bytes: u64,
    /// Finished with summary and index.
    pub finished: bool,
    /// Reading stopped at a damaged or incomplete record.
    pub truncated: bool,
    /// All messages.
    pub messages: u64,
    /// Metadata records.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Attachment names and sizes (bytes).
    pub attachments: BTreeMap<String, u64>,
    /// Channels by topic.
    pub channels: BTreeMap<String, ChannelSummary>,
}

/// Summarizes a recording (finished or crashed).
pub fn summary(path: impl AsRef<Path>) -> TpResult<FileSummary> {
    let path = path.as_ref();
    let c = read_file(path)?;
    let mut channels: BTreeMap<String, ChannelSummary> = BTreeMap::new();
    for m in &c.messages {
        let e = channels
            .entry(m.topic.clone())
            .or_insert_with(|| ChannelSummary {
                schema: m.schema_name.clone(),
                encoding: m.message_encoding.clone(),
                messages: 0,
                bytes: 0,
                time_range_ns: (m.log_time_ns, m.log_time_ns),
            });
        e.messages += 1;
        e.bytes += m.data.len() as u64;
        e.time_range_ns.0 = e.time_range_ns.0.min(m.log_time_ns);
        e.time_range_ns.1 = e.time_range_ns.1.max(m.log_time_ns);
    }
    Ok(FileSummary {
        path: path.to_path_buf(),
        bytes: c.bytes,
        finished: c.finished,
        truncated: c.truncated,
        messages: c.messages.len() as u64,
        metadata: c.metadata,
        attachments: c
            .attachments
            .iter()
            .map(|(k, v)| (k.clone(), v.len() as u64))
            .collect(),
        channels,
    })
}

impl fmt::Display for FileSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let state = match (self.finished, self.truncated) {
            (true, _) => "finished (summary and index present)",
            (false, true) => "NOT finished: truncated, read up to the last complete record",
            (false, false) => "NOT finished: no summary (writer stopped at a record boundary)",
        };
        writeln!(f, "{}", self.path.display())?;
        writeln!(f, "  size: {} bytes, {}", self.bytes, state)?;
        for (name, kv) in &self.metadata {
            writeln!(f, "  metadata `{name}`:")?;
            for (k, v) in kv {
                writeln!(f, "    {k} = {v}")?;
            }
        }
        for (name, n) in &self.attachments {
            writeln!(f, "  attachment {name} ({n} bytes)")?;
        }
        writeln!(f, "  {} messages:", self.messages)?;
        for (topic, c) in &self.channels {
            writeln!(
                f,
                "    {topic:<28} {:>6} msgs {:>10} B  {:<28} t = {:.3} .. {:.3} s",
                c.messages,
                c.bytes,
                c.schema,
                c.time_range_ns.0 as f64 * 1e-9,
                c.time_range_ns.1 as f64 * 1e-9
            )?;
        }
        Ok(())
    }
}
