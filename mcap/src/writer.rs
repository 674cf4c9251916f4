//! [`Recording`]: an MCAP file with every channel of [`Channel::ALL`], messages in JSON.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::channel::{Channel, MESSAGE_ENCODING, SCHEMA_ENCODING};

/// Profile field of the MCAP header (no ROS profile: the channels are Foxglove's).
pub const PROFILE: &str = "";
/// Library field of the MCAP header.
pub const LIBRARY: &str = concat!("mimic ", env!("CARGO_PKG_VERSION"));

/// Why a recording could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The file could not be created.
    #[error("{}: {error}", path.display())]
    Create {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        error: std::io::Error,
    },
    /// Writing MCAP failed.
    #[error("{}: writing MCAP: {error}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The MCAP library's error.
        error: mcap::McapError,
    },
    /// A message could not be encoded.
    #[error("{}: encoding a {topic} message: {error}", path.display())]
    Encode {
        /// The file.
        path: PathBuf,
        /// The channel's topic.
        topic: &'static str,
        /// The encoder's error.
        error: serde_json::Error,
    },
}

/// How many messages a recording holds per channel.
pub type MessageCounts = BTreeMap<&'static str, u64>;

/// An MCAP recording being written: every channel of [`Channel::ALL`] is added when it is
/// created, so a recording always has the same channels (some may hold no message).
pub struct Recording<W: Write + Seek = BufWriter<File>> {
    writer: mcap::Writer<W>,
    path: PathBuf,
    ids: [u16; Channel::ALL.len()],
    sequence: [u32; Channel::ALL.len()],
    buf: Vec<u8>,
}

impl Recording {
    /// Creates (or replaces) the file at `path`.
    pub fn create(path: &Path) -> Result<Recording, WriteError> {
        let file = File::create(path).map_err(|error| WriteError::Create {
            path: path.to_path_buf(),
            error,
        })?;
        Recording::new(BufWriter::new(file), path)
    }
}

impl<W: Write + Seek> Recording<W> {
    /// A recording into `w`; `path` names it in errors.
    pub fn new(w: W, path: &Path) -> Result<Recording<W>, WriteError> {
        let mcap_err = |error| WriteError::Mcap {
            path: path.to_path_buf(),
            error,
        };
        let mut writer = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(LIBRARY)
            .compression(Some(mcap::Compression::Zstd))
            .create(w)
            .map_err(mcap_err)?;
        let mut ids = [0u16; Channel::ALL.len()];
        let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
        for (k, c) in Channel::ALL.iter().enumerate() {
            let schema = match schemas.get(c.schema_name()) {
                Some(&id) => id,
                None => {
                    let id = writer
                        .add_schema(c.schema_name(), SCHEMA_ENCODING, c.schema().as_bytes())
                        .map_err(mcap_err)?;
                    schemas.insert(c.schema_name(), id);
                    id
                }
            };
            ids[k] = writer
                .add_channel(schema, c.topic(), MESSAGE_ENCODING, &BTreeMap::new())
                .map_err(mcap_err)?;
        }
        Ok(Recording {
            writer,
            path: path.to_path_buf(),
            ids,
            sequence: [0; Channel::ALL.len()],
            buf: Vec::with_capacity(4096),
        })
    }

    /// Writes `message` on `channel` at `log_time_ns` (also its publish time).
    pub fn write<T: Serialize>(
        &mut self,
        channel: Channel,
        log_time_ns: u64,
        message: &T,
    ) -> Result<(), WriteError> {
        let k = index(channel);
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, message).map_err(|error| WriteError::Encode {
            path: self.path.clone(),
            topic: channel.topic(),
            error,
        })?;
        self.sequence[k] = self.sequence[k].wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: self.ids[k],
            sequence: self.sequence[k],
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.writer
            .write_to_known_channel(&header, &self.buf)
            .map_err(|error| WriteError::Mcap {
                path: self.path.clone(),
                error,
            })
    }

    /// Messages written so far on `channel`.
    pub fn count(&self, channel: Channel) -> u64 {
        u64::from(self.sequence[index(channel)])
    }

    /// Writes the summary and the footer and flushes; returns the messages per topic.
    pub fn finish(mut self) -> Result<MessageCounts, WriteError> {
        let counts = Channel::ALL
            .iter()
            .map(|&c| (c.topic(), self.count(c)))
            .collect();
        self.writer.finish().map_err(|error| WriteError::Mcap {
            path: self.path.clone(),
            error,
        })?;
        let mut w = self.writer.into_inner();
        w.flush().map_err(|error| WriteError::Create {
            path: self.path.clone(),
            error,
        })?;
        Ok(counts)
    }
}

fn index(channel: Channel) -> usize {
    Channel::ALL
        .iter()
        .position(|&c| c == channel)
        .expect("every channel is in Channel::ALL")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::{Log, LogLevel, Timestamp};

    #[test]
    fn a_recording_reads_back_with_its_channels_schemas_and_times() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("r.mcap");
        let mut r = Recording::create(&path).expect("create");
        for k in 0..5u64 {
            let t = 1_000_000 * k;
            let log = Log::new(
                Timestamp::from_nanos(t),
                LogLevel::Info,
                "test",
                format!("{k}"),
            );
            r.write(Channel::Events, t, &log).expect("write");
        }
        let counts = r.finish().expect("finish");
        assert_eq!(counts["/events"], 5);
        assert_eq!(counts["/tf"], 0);
        let bytes = std::fs::read(&path).expect("read");
        let summary = mcap::Summary::read(&bytes)
            .expect("summary")
            .expect("present");
        assert_eq!(summary.channels.len(), Channel::ALL.len());
        let mut times = Vec::new();
        for m in mcap::MessageStream::new(&bytes).expect("stream") {
            let m = m.expect("message");
            assert_eq!(m.channel.topic, "/events");
            let schema = m.channel.schema.as_ref().expect("schema");
            assert_eq!(schema.name, "foxglove.Log");
            assert_eq!(schema.encoding, "jsonschema");
            let log: Log = serde_json::from_slice(&m.data).expect("a Log");
            assert_eq!(log.timestamp.nanos(), m.log_time);
            times.push(m.log_time);
        }
        assert_eq!(times, vec![0, 1_000_000, 2_000_000, 3_000_000, 4_000_000]);
    }
}
