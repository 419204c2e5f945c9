//! A linear reader of an MCAP file's data section that stops cleanly, never panicking, at the
//! first record it cannot use: cut off, unfinished or corrupt.
//!
//! Records are read one at a time (memory bounded by the largest record, about one chunk);
//! each record's length is checked against what is left of the file before it is read. A
//! chunk is decoded whole, its CRC checked, before any of its records is handed on, so a
//! damaged chunk contributes nothing. A chunk whose record framing (opcode and length) is
//! intact but whose contents are damaged (a bad CRC, bad compressed data) is skipped and
//! listed in [`ScanEnd::skipped`], and reading goes on with the next record. Damage that
//! breaks the framing (a record whose length runs past the end of the file, an unknown opcode,
//! a record that does not parse) makes the reader search forward for the next intact record
//! it can trust — a chunk whose CRC checks, a metadata record that parses, the `DataEnd`
//! record — and go on from there, the bytes in between listed as skipped; with none found,
//! reading stops there. What the visitor sees is every record of every good chunk, in file
//! order. Index records are skipped; reading ends at the `DataEnd` record (the summary
//! section after it repeats what was read).

use std::fmt;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::{op, Header, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::BagError;

/// Largest decompressed chunk accepted [bytes] (the writer closes chunks at 1 MiB; a larger
/// size in a chunk header is taken as corruption rather than allocated).
pub const MAX_CHUNK_BYTES: u64 = 64 << 20;

/// Why reading stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StopReason {
    /// The `DataEnd` record was reached: the file was finished.
    Complete,
    /// The file ends exactly after a record, without `DataEnd` (the writer stopped between
    /// chunks and never finished the file).
    EndOfFile,
    /// The chunk at `offset` was still open when the writer stopped (its length is the
    /// writer's placeholder); its `available` bytes are lost.
    UnfinishedChunk {
        /// Offset of the chunk record [bytes].
        offset: u64,
        /// Bytes from there to the end of the file.
        available: u64,
    },
    /// The record at `offset` is cut off: it needs `needed` bytes, `available` are left.
    Truncated {
        /// Offset of the record [bytes].
        offset: u64,
        /// Its opcode, if the file still holds it.
        opcode: Option<u8>,
        /// Bytes the record needs (opcode, length and body).
        needed: u64,
        /// Bytes left in the file from `offset`.
        available: u64,
    },
    /// The record at `offset` is unreadable.
    Corrupt {
        /// Offset of the record [bytes].
        offset: u64,
        /// Its opcode.
        opcode: u8,
        /// What is wrong.
        detail: String,
    },
}

impl StopReason {
    /// Whether the file was finished (`DataEnd` reached).
    pub fn is_complete(&self) -> bool {
        matches!(self, StopReason::Complete)
    }
}

fn opcode_name(op: u8) -> String {
    let name = match op {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        op::MESSAGE_INDEX => "message index",
        op::CHUNK_INDEX => "chunk index",
        op::ATTACHMENT => "attachment",
        op::ATTACHMENT_INDEX => "attachment index",
        op::STATISTICS => "statistics",
        op::METADATA => "metadata",
        op::METADATA_INDEX => "metadata index",
        op::SUMMARY_OFFSET => "summary offset",
        op::DATA_END => "data end",
        _ => return format!("opcode 0x{op:02x}"),
    };
    format!("{name} record")
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopReason::Complete => write!(f, "complete (data end record reached)"),
            StopReason::EndOfFile => write!(
                f,
                "file ends after a complete record without a data end record (not finished)"
            ),
            StopReason::UnfinishedChunk { offset, available } => write!(
                f,
                "chunk at byte {offset} was still open when the writer stopped ({available} bytes lost)"
            ),
            StopReason::Truncated {
                offset,
                opcode,
                needed,
                available,
            } => write!(
                f,
                "{} at byte {offset} is cut off: needs {needed} bytes, {available} left",
                opcode.map_or("record".to_string(), opcode_name)
            ),
            StopReason::Corrupt {
                offset,
                opcode,
                detail,
            } => write!(
                f,
                "{} at byte {offset} is corrupt: {detail}",
                opcode_name(*opcode)
            ),
        }
    }
}

/// Where and why reading stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScanEnd {
    /// Bytes read as complete, usable records: the offset just after the last one.
    pub readable_bytes: u64,
    /// Length of the file [bytes].
    pub file_bytes: u64,
    /// Complete chunks read.
    pub chunks: u64,
    /// Why reading stopped.
    pub reason: StopReason,
    /// What was skipped, in file order: chunks whose contents were damaged (framing intact)
    /// and stretches of broken framing up to the next intact record.
    pub skipped: Vec<SkippedChunk>,
}

/// A damaged part of the file that was skipped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SkippedChunk {
    /// Offset of the chunk record, or of the first byte of the broken framing [bytes].
    pub offset: u64,
    /// Bytes skipped.
    pub bytes: u64,
    /// `false`: one chunk whose contents are damaged; `true`: the record framing broke at
    /// `offset` and reading resumed at the next intact record, `offset + bytes`.
    pub framing: bool,
    /// What was wrong.
    pub detail: String,
}

/// Bytes searched per read while looking for the next intact record.
const RESYNC_WINDOW: usize = 1 << 20;

/// Largest metadata record a forward search accepts [bytes].
const MAX_METADATA_BYTES: u64 = 1 << 20;

/// A linear reader positioned after the magic and header record.
pub struct Scanner<R: Read> {
    input: R,
    path: PathBuf,
    file_bytes: u64,
    pos: u64,
    header: Header,
}

impl Scanner<BufReader<std::fs::File>> {
    /// Opens `path` and reads its magic and header record. Errors: the file is missing
    /// ([`BagError::Open`]), empty ([`BagError::Empty`]), not MCAP ([`BagError::NotMcap`]),
    /// or cut inside the magic or header ([`BagError::TruncatedHeader`]).
    pub fn open(path: &Path) -> Result<Self, BagError> {
        let file = std::fs::File::open(path).map_err(|e| BagError::Open {
            path: path.to_path_buf(),
            source: e,
        })?;
        let len = file
            .metadata()
            .map_err(|e| BagError::io(path, "cannot read file size", e))?
            .len();
        Scanner::new(BufReader::with_capacity(1 << 16, file), len, path)
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Reads up to `buf.len()` bytes; returns how many (fewer only at the end of the input).
fn read_full<R: Read>(r: &mut R, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// One record's opcode and body, or why it could not be read.
enum Raw {
    Record(u8, Vec<u8>),
    Stop(StopReason),
}

impl<R: Read + Seek> Scanner<R> {
    /// Reads the magic and header record from `input`, a file of `file_bytes` bytes named
    /// `path` (for messages).
    pub fn new(mut input: R, file_bytes: u64, path: &Path) -> Result<Self, BagError> {
        let path_buf = path.to_path_buf();
        if file_bytes == 0 {
            return Err(BagError::Empty { path: path_buf });
        }
        let mut magic = [0u8; 8];
        let n = read_full(&mut input, &mut magic)
            .map_err(|e| BagError::io(path, "cannot read the magic", e))?;
        if n == 0 {
            return Err(BagError::Empty { path: path_buf });
        }
        if magic[..n] != mcap::MAGIC[..n] {
            return Err(BagError::NotMcap {
                path: path_buf,
                found: hex(&magic[..n]),
            });
        }
        if n < 8 {
            return Err(BagError::TruncatedHeader {
                path: path_buf,
                part: "magic",
                len: file_bytes,
            });
        }
        let mut s = Scanner {
            input,
            path: path_buf,
            file_bytes,
            pos: 8,
            header: Header {
                profile: String::new(),
                library: String::new(),
            },
        };
        match s.read_raw()? {
            Raw::Record(op::HEADER, body) => match mcap::parse_record(op::HEADER, &body) {
                Ok(Record::Header(h)) => s.header = h,
                Ok(_) => unreachable!("parse_record of a header opcode gives a header"),
                Err(e) => {
                    return Err(BagError::BadHeader {
                        path: s.path,
                        detail: e.to_string(),
                    })
                }
            },
            Raw::Record(other, _) => {
                return Err(BagError::BadHeader {
                    path: s.path,
                    detail: format!("the first record is a {}", opcode_name(other)),
                })
            }
            Raw::Stop(StopReason::Corrupt { detail, .. }) => {
                return Err(BagError::BadHeader {
                    path: s.path,
                    detail,
                })
            }
            Raw::Stop(_) => {
                return Err(BagError::TruncatedHeader {
                    path: s.path,
                    part: "header record",
                    len: file_bytes,
                })
            }
        }
        Ok(s)
    }

    /// The file's header record (profile and library).
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// Reads the next record's opcode, length and body, checking the length against what is
    /// left of the file first.
    fn read_raw(&mut self) -> Result<Raw, BagError> {
        let offset = self.pos;
        let available = self.file_bytes.saturating_sub(offset);
        let mut head = [0u8; 9];
        let n = read_full(&mut self.input, &mut head)
            .map_err(|e| BagError::io(&self.path, format!("read at byte {offset}"), e))?;
        if n < 9 {
            return Ok(Raw::Stop(StopReason::Truncated {
                offset,
                opcode: (n > 0).then_some(head[0]),
                needed: 9,
                available: n as u64,
            }));
        }
        let opcode = head[0];
        let len = u64::from_le_bytes(head[1..9].try_into().expect("8 bytes"));
        if opcode == op::CHUNK && len == u64::MAX {
            return Ok(Raw::Stop(StopReason::UnfinishedChunk { offset, available }));
        }
        let needed = len.saturating_add(9);
        if needed > available {
            return Ok(Raw::Stop(StopReason::Truncated {
                offset,
                opcode: Some(opcode),
                needed,
                available,
            }));
        }
        let mut body = vec![0u8; len as usize];
        let got = read_full(&mut self.input, &mut body)
            .map_err(|e| BagError::io(&self.path, format!("read at byte {offset}"), e))?;
        if got < body.len() {
            // The file shrank while being read.
            return Ok(Raw::Stop(StopReason::Truncated {
                offset,
                opcode: Some(opcode),
                needed,
                available: 9 + got as u64,
            }));
        }
        self.pos += needed;
        Ok(Raw::Record(opcode, body))
    }

    /// Reads the data section, handing `visit` every schema, channel, message, metadata and
    /// attachment record (those inside chunks unpacked, each chunk only once it has decoded
    /// completely with a good CRC), until `DataEnd` or the first unusable record. Errors only
    /// if reading the file fails or `visit` fails; a damaged file is an `Ok` with the reason in
    /// [`ScanEnd::reason`].
    pub fn run(
        mut self,
        mut visit: impl FnMut(Record<'static>) -> Result<(), BagError>,
    ) -> Result<ScanEnd, BagError> {
        let mut chunks = 0u64;
        let mut skipped = Vec::new();
        let reason = loop {
            let offset = self.pos;
            if offset >= self.file_bytes {
                break StopReason::EndOfFile;
            }
            // A record that breaks the framing: where, and why.
            let broken = match self.read_raw()? {
                Raw::Stop(r @ (StopReason::Truncated { .. } | StopReason::Corrupt { .. })) => {
                    Some(r)
                }
                Raw::Stop(r) => break r,
                Raw::Record(opcode, body) => {
                    let corrupt = |detail: String| {
                        Some(StopReason::Corrupt {
                            offset,
                            opcode,
                            detail,
                        })
                    };
                    match opcode {
                        op::DATA_END | op::FOOTER => break StopReason::Complete,
                        op::CHUNK => {
                            match decode_chunk(&body) {
                                Ok(records) => {
                                    chunks += 1;
                                    for r in records {
                                        visit(r)?;
                                    }
                                }
                                // The record's length was plausible and it was read whole:
                                // the next record starts after it.
                                Err(detail) => skipped.push(SkippedChunk {
                                    offset,
                                    bytes: self.pos - offset,
                                    framing: false,
                                    detail,
                                }),
                            }
                            None
                        }
                        op::SCHEMA | op::CHANNEL | op::MESSAGE | op::METADATA | op::ATTACHMENT => {
                            match mcap::parse_record(opcode, &body) {
                                Ok(r) => {
                                    visit(r.into_owned())?;
                                    None
                                }
                                Err(e) => corrupt(e.to_string()),
                            }
                        }
                        // Not needed, but parsed: a damaged record often fails here.
                        op::MESSAGE_INDEX
                        | op::CHUNK_INDEX
                        | op::ATTACHMENT_INDEX
                        | op::STATISTICS
                        | op::METADATA_INDEX
                        | op::SUMMARY_OFFSET => mcap::parse_record(opcode, &body)
                            .err()
                            .and_then(|e| corrupt(e.to_string())),
                        0x80..=0xff => None, // private records
                        _ => corrupt("not a record opcode of the MCAP data section".into()),
                    }
                }
            };
            if let Some(r) = broken {
                if !self.resync(offset, &r, &mut skipped)? {
                    break r;
                }
            }
        };
        Ok(ScanEnd {
            readable_bytes: self.pos,
            file_bytes: self.file_bytes,
            chunks,
            reason,
            skipped,
        })
    }
}

impl<R: Read + Seek> Scanner<R> {
    /// After the framing broke at `offset` (`why`): searches forward for the next intact
    /// record ([`Scanner::intact_at`]); if there is one, notes the bytes in between in
    /// `skipped`, positions the reader there and returns `true`; else leaves the position at
    /// `offset` and returns `false`.
    fn resync(
        &mut self,
        offset: u64,
        why: &StopReason,
        skipped: &mut Vec<SkippedChunk>,
    ) -> Result<bool, BagError> {
        let found = self.find_intact(offset + 1)?;
        let at = found.unwrap_or(offset);
        self.seek(at)?;
        if let Some(next) = found {
            skipped.push(SkippedChunk {
                offset,
                bytes: next - offset,
                framing: true,
                detail: format!("{why}; reading resumed at the next intact record, byte {next}"),
            });
        }
        Ok(found.is_some())
    }

    fn seek(&mut self, to: u64) -> Result<(), BagError> {
        self.input
            .seek(SeekFrom::Start(to))
            .map_err(|e| BagError::io(&self.path, format!("seek to byte {to}"), e))?;
        self.pos = to;
        Ok(())
    }

    /// The offset of the first intact record at or after `from`, reading the file a window
    /// at a time (memory bounded by the window and the largest candidate record).
    fn find_intact(&mut self, from: u64) -> Result<Option<u64>, BagError> {
        let mut buf = vec![0u8; RESYNC_WINDOW + 8];
        let mut start = from;
        while start.saturating_add(9) <= self.file_bytes {
            self.seek(start)?;
            let n = read_full(&mut self.input, &mut buf)
                .map_err(|e| BagError::io(&self.path, format!("read at byte {start}"), e))?;
            // Candidates whose 9-byte opcode and length lie inside what was read; the 8
            // bytes of overlap carry the last ones into the next window.
            for i in 0..n.saturating_sub(8) {
                let opcode = buf[i];
                if !matches!(opcode, op::CHUNK | op::METADATA | op::DATA_END) {
                    continue;
                }
                let len = u64::from_le_bytes(buf[i + 1..i + 9].try_into().expect("8 bytes"));
                let at = start + i as u64;
                if self.intact_at(at, opcode, len)? {
                    return Ok(Some(at));
                }
            }
            if n < buf.len() {
                break;
            }
            start += RESYNC_WINDOW as u64;
        }
        Ok(None)
    }

    /// Whether the record at `at` with `opcode` and body length `len` is one a forward search
    /// can trust: a chunk that decodes with a good CRC, a metadata record that parses with a
    /// name, or the 4-byte `DataEnd` record — each wholly inside the file.
    fn intact_at(&mut self, at: u64, opcode: u8, len: u64) -> Result<bool, BagError> {
        let limit = match opcode {
            op::CHUNK => MAX_CHUNK_BYTES + 4096,
            op::METADATA => MAX_METADATA_BYTES,
            _ => 4,
        };
        if len > limit || at + 9 + len > self.file_bytes || (opcode == op::DATA_END && len != 4) {
            return Ok(false);
        }
        self.seek(at + 9)?;
        let mut body = vec![0u8; len as usize];
        let got = read_full(&mut self.input, &mut body)
            .map_err(|e| BagError::io(&self.path, format!("read at byte {}", at + 9), e))?;
        if got < body.len() {
            return Ok(false);
        }
        Ok(match opcode {
            op::CHUNK => decode_chunk(&body).is_ok(),
            op::METADATA => {
                matches!(mcap::parse_record(op::METADATA, &body), Ok(Record::Metadata(m)) if !m.name.is_empty())
            }
            _ => mcap::parse_record(op::DATA_END, &body).is_ok(),
        })
    }
}

/// Decodes a chunk record's body into its records, or says why it cannot. The whole chunk is
/// decompressed and its CRC checked before any record in it is parsed, and no buffer larger
/// than the chunk's stated sizes (at most [`MAX_CHUNK_BYTES`]) is allocated, so damaged bytes
/// cannot make the reader allocate wildly.
fn decode_chunk(body: &[u8]) -> Result<Vec<Record<'static>>, String> {
    let header = match mcap::parse_record(op::CHUNK, body) {
        Ok(Record::Chunk { header, .. }) => header,
        Ok(_) => return Err("not a chunk".into()),
        Err(e) => return Err(e.to_string()),
    };
    match header.compression.as_str() {
        "" | "zstd" | "lz4" => {}
        other => return Err(format!("unsupported compression {other:?}")),
    }
    if header.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(format!(
            "uncompressed size {} bytes is implausible (limit {MAX_CHUNK_BYTES})",
            header.uncompressed_size
        ));
    }
    if header.compression.is_empty() && header.uncompressed_size != header.compressed_size {
        return Err(format!(
            "uncompressed chunk of {} bytes claims {} uncompressed",
            header.compressed_size, header.uncompressed_size
        ));
    }
    let limit = header.uncompressed_size.max(header.compressed_size) as usize + 1;
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(limit),
    );
    let mut head = [0u8; 9];
    head[0] = op::CHUNK;
    head[1..].copy_from_slice(&(body.len() as u64).to_le_bytes());
    let mut src = (&head[..]).chain(body);
    let mut out = Vec::new();
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| e.to_string())? {
            LinearReadEvent::ReadRequest(n) => {
                let buf = reader.insert(n);
                let k = src.read(buf).map_err(|e| e.to_string())?;
                reader.notify_read(k);
            }
            LinearReadEvent::Record { opcode, data } => {
                // Only these belong in a chunk; anything else is ignored.
                if let r @ (Record::Schema { .. } | Record::Channel(_) | Record::Message { .. }) =
                    mcap::parse_record(opcode, data).map_err(|e| e.to_string())?
                {
                    out.push(r.into_owned())
                }
            }
        }
    }
    Ok(out)
}
