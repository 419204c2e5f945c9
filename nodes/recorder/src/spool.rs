//! [`SpoolSink`]: a [`Sink`] whose file I/O happens on a writer thread (feature `cli`: the
//! recorder's wiring, not its node logic).
//!
//! The recorder node writes a recording through [`crate::BagWriter`], which finishes a
//! zstd chunk every [`crate::FLUSH_PERIOD_NS`] of log time and flushes its sink. With a file
//! as the sink that flush is a `write(2)` on the reception thread: a disk that stalls
//! (writeback, a slow or full device) stalls the reception of every topic with it. A
//! `SpoolSink` only queues the bytes of each finished chunk (a bounded queue of
//! [`SPOOL_DEPTH`] buffers, about that many chunks) and returns; the writer thread writes
//! them in order and syncs the file when asked. A full queue makes the reception wait
//! (nothing is dropped) and is counted and logged ([`SpoolSink::stalls`]); a write error on
//! the thread is returned by the next write or flush, so the recording ends as with a
//! direct file, keeping what was written before.
//!
//! The sink does not seek: the writer made by [`crate::BagWriter::spooled`] buffers each
//! chunk in memory (mcap's non-seeking mode), which writes the same bytes.

use std::io::{self, Seek, SeekFrom, Write};
use std::path::Path;
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crate::writer::Sink;
use crate::{BagError, BagWriter};

/// Buffers the queue holds before the reception waits (each about one chunk, 100 ms of the
/// rig's topics: 64 are about 6 s of a writer that does not write).
pub const SPOOL_DEPTH: usize = 64;
/// Bytes a buffer collects before it is queued even without a flush.
const SPOOL_BUFFER: usize = 1 << 20;

impl BagWriter<SpoolSink> {
    /// Creates the file `path` (never overwriting an existing one: [`BagError::Exists`]) and
    /// a recording on it whose file I/O runs on a writer thread ([`SpoolSink`], queue depth
    /// [`SPOOL_DEPTH`]).
    pub fn spooled(path: &Path) -> Result<Self, BagError> {
        let file = crate::create_new(path)?;
        let sink = SpoolSink::spawn(file, SPOOL_DEPTH)
            .map_err(|e| BagError::io(path, "start the writer thread", e))?;
        BagWriter::with_seeking(sink, path, false)
    }
}

enum Job {
    Write(Vec<u8>),
    Sync(SyncSender<io::Result<()>>),
}

/// A [`Sink`] that hands its bytes to a writer thread (see the module doc).
pub struct SpoolSink {
    buf: Vec<u8>,
    pos: u64,
    tx: Option<SyncSender<Job>>,
    /// Emptied buffers the thread hands back for reuse.
    recycled: Receiver<Vec<u8>>,
    /// The first error of the writer thread.
    error: Arc<Mutex<Option<io::Error>>>,
    thread: Option<JoinHandle<()>>,
    stalls: u64,
    /// The queue's depth [buffers].
    depth: usize,
}

impl SpoolSink {
    /// Starts the writer thread on `out` with a queue of `depth` buffers.
    pub fn spawn<W: Sink + Send + 'static>(out: W, depth: usize) -> io::Result<Self> {
        let (tx, rx) = mpsc::sync_channel::<Job>(depth.max(1));
        let (back_tx, back_rx) = mpsc::sync_channel::<Vec<u8>>(depth.max(1));
        let error = Arc::new(Mutex::new(None));
        let thread_error = Arc::clone(&error);
        let thread = std::thread::Builder::new()
            .name("recorder-writer".into())
            .spawn(move || write_jobs(out, &rx, &back_tx, &thread_error))?;
        Ok(Self {
            buf: Vec::with_capacity(SPOOL_BUFFER),
            pos: 0,
            tx: Some(tx),
            recycled: back_rx,
            error,
            thread: Some(thread),
            stalls: 0,
            depth: depth.max(1),
        })
    }

    /// How often the queue was full and the reception waited for the writer thread.
    pub fn stalls(&self) -> u64 {
        self.stalls
    }

    /// The writer thread's first error, if any (taken: it is reported once).
    fn take_error(&self) -> Option<io::Error> {
        self.error.lock().map_or(None, |mut e| e.take())
    }

    /// Queues the collected bytes; waits (counted) while the queue is full.
    fn send(&mut self) -> io::Result<()> {
        if let Some(e) = self.take_error() {
            return Err(e);
        }
        if self.buf.is_empty() {
            return Ok(());
        }
        let next = self
            .recycled
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(SPOOL_BUFFER));
        let full = std::mem::replace(&mut self.buf, next);
        self.queue(Job::Write(full))
    }

    fn queue(&mut self, job: Job) -> io::Result<()> {
        let gone = || io::Error::new(io::ErrorKind::BrokenPipe, "the writer thread ended");
        let Some(tx) = self.tx.as_ref() else {
            return Err(gone());
        };
        match tx.try_send(job) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(job)) => {
                self.stalls += 1;
                if self.stalls == 1 || self.stalls.is_multiple_of(100) {
                    log::warn!(
                        "the recording's writer is {} chunks behind: reception waits for the \
                         disk ({} times so far)",
                        self.depth,
                        self.stalls
                    );
                }
                tx.send(job).map_err(|_| gone())
            }
            Err(TrySendError::Disconnected(_)) => Err(gone()),
        }
    }
}

/// The writer thread: writes the queued buffers in order, hands them back emptied, and
/// syncs on request. After the first write error it writes nothing more (the error waits
/// for the reception side) but still answers syncs, with the error.
fn write_jobs<W: Sink>(
    mut out: W,
    rx: &Receiver<Job>,
    back: &SyncSender<Vec<u8>>,
    error: &Mutex<Option<io::Error>>,
) {
    let mut failed = false;
    for job in rx {
        match job {
            Job::Write(mut data) => {
                if !failed {
                    if let Err(e) = out.write_all(&data) {
                        failed = true;
                        if let Ok(mut slot) = error.lock() {
                            *slot = Some(e);
                        }
                    }
                }
                data.clear();
                let _ = back.try_send(data);
            }
            Job::Sync(reply) => {
                let r = if failed {
                    Err(io::Error::other("an earlier write failed"))
                } else {
                    out.sync()
                };
                let _ = reply.send(r);
            }
        }
    }
    let _ = out.flush();
}

impl Write for SpoolSink {
    fn write(&mut self, data: &[u8]) -> io::Result<usize> {
        if let Some(e) = self.take_error() {
            return Err(e);
        }
        self.buf.extend_from_slice(data);
        self.pos += data.len() as u64;
        if self.buf.len() >= SPOOL_BUFFER {
            self.send()?;
        }
        Ok(data.len())
    }

    /// Queues what was written; does not wait for the disk.
    fn flush(&mut self) -> io::Result<()> {
        self.send()
    }
}

impl Seek for SpoolSink {
    /// Only the position is known here: `Current(0)`, `Start(pos)` and `End(0)` report it;
    /// any other seek is unsupported.
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        match to {
            SeekFrom::Current(0) | SeekFrom::End(0) => Ok(self.pos),
            SeekFrom::Start(p) if p == self.pos => Ok(self.pos),
            _ => Err(io::Error::new(
                io::ErrorKind::Unsupported,
                "a spooled recording is written forward only",
            )),
        }
    }
}

impl Sink for SpoolSink {
    /// Queues what was written and waits until the writer thread has written and synced it.
    fn sync(&mut self) -> io::Result<()> {
        self.send()?;
        let (reply_tx, reply_rx) = mpsc::sync_channel(1);
        self.queue(Job::Sync(reply_tx))?;
        reply_rx
            .recv()
            .map_err(|_| io::Error::new(io::ErrorKind::BrokenPipe, "the writer thread ended"))?
    }
}

impl Drop for SpoolSink {
    /// Queues what is left, ends the queue and waits for the thread to write it.
    fn drop(&mut self) {
        let _ = self.send();
        self.tx.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;
    use std::sync::mpsc::Sender;

    use super::*;

    /// A sink writing into memory the test reads afterwards; its first write waits for the
    /// gate (a stalled disk), if it has one; it fails once more than `fail_after` bytes would
    /// be in it.
    struct Shared {
        bytes: Arc<Mutex<Vec<u8>>>,
        gate: Option<Receiver<()>>,
        fail_after: usize,
    }

    impl Write for Shared {
        fn write(&mut self, data: &[u8]) -> io::Result<usize> {
            if let Some(g) = self.gate.take() {
                g.recv().map_err(|_| io::Error::other("gate dropped"))?;
            }
            let mut b = self.bytes.lock().unwrap();
            if b.len() + data.len() > self.fail_after {
                return Err(io::Error::other("device full"));
            }
            b.extend_from_slice(data);
            Ok(data.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    impl Seek for Shared {
        fn seek(&mut self, _: SeekFrom) -> io::Result<u64> {
            Err(io::Error::new(io::ErrorKind::Unsupported, "forward only"))
        }
    }

    impl Sink for Shared {
        fn sync(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    fn shared(fail_after: usize) -> (Shared, Arc<Mutex<Vec<u8>>>, Sender<()>) {
        let bytes = Arc::new(Mutex::new(Vec::new()));
        let (open, gate) = mpsc::channel();
        let sink = Shared {
            bytes: Arc::clone(&bytes),
            gate: Some(gate),
            fail_after,
        };
        (sink, bytes, open)
    }

    /// `seconds` of a 1 kHz topic: one message per millisecond of log time from 1 s on.
    fn record<W: Write + Seek>(w: &mut BagWriter<W>, seconds: u64) -> Result<u64, BagError> {
        let ch = w.add_topic_raw("/t", "std_msgs/msg/UInt32", "uint32 data\n", "")?;
        let n = seconds * 1000;
        for i in 0..n {
            let t = 1_000_000_000 + i * 1_000_000;
            let cdr = [0, 1, 0, 0, (i & 0xff) as u8, (i >> 8) as u8, 0, 0];
            w.write(ch, i as u32 + 1, t, t, &cdr)?;
        }
        Ok(n)
    }

    fn messages(bytes: &[u8]) -> usize {
        let mut n = 0;
        for m in mcap::MessageStream::new(bytes).unwrap() {
            m.unwrap();
            n += 1;
        }
        n
    }

    /// The spooled writer (non-seeking mcap, bytes through the thread) writes the file the
    /// direct one writes, byte for byte.
    #[test]
    fn a_spooled_recording_has_the_bytes_of_a_direct_one() {
        let path = Path::new("mem.mcap");
        let mut direct = BagWriter::new(Cursor::new(Vec::new()), path).unwrap();
        record(&mut direct, 1).unwrap();
        let direct = direct.finish().unwrap().into_inner();

        let (sink, bytes, open) = shared(usize::MAX);
        open.send(()).unwrap();
        let sink = SpoolSink::spawn(sink, 4).unwrap();
        let mut spooled = BagWriter::with_seeking(sink, path, false).unwrap();
        record(&mut spooled, 1).unwrap();
        drop(spooled.finish().unwrap()); // joins the writer thread
        let spooled = bytes.lock().unwrap().clone();
        assert_eq!(messages(&spooled), 1000);
        assert!(
            direct == spooled,
            "{} vs {} bytes",
            direct.len(),
            spooled.len()
        );
    }

    /// While the disk does not take a byte (the writer thread waits at the gate), the
    /// recording goes on: 2 s of messages, 20 finished chunks, are accepted without a wait,
    /// and none of it is on the disk yet. Opened, the disk gets all of it.
    #[test]
    fn reception_goes_on_while_the_disk_stalls() {
        let (sink, bytes, open) = shared(usize::MAX);
        let sink = SpoolSink::spawn(sink, SPOOL_DEPTH).unwrap();
        let mut w = BagWriter::with_seeking(sink, Path::new("mem.mcap"), false).unwrap();
        assert_eq!(record(&mut w, 2).unwrap(), 2000);
        assert!(bytes.lock().unwrap().is_empty());
        open.send(()).unwrap();
        let sink = w.finish().unwrap();
        assert_eq!(sink.stalls(), 0);
        drop(sink);
        assert_eq!(messages(&bytes.lock().unwrap()), 2000);
    }

    /// A disk that fails: the error reaches the recording (by the end at the latest, as a
    /// failed finish or sync), and the bytes written before it stay as they were.
    #[test]
    fn a_write_error_on_the_thread_ends_the_recording_and_keeps_what_was_written() {
        let (sink, bytes, open) = shared(2_000);
        open.send(()).unwrap();
        let sink = SpoolSink::spawn(sink, SPOOL_DEPTH).unwrap();
        let mut w = BagWriter::with_seeking(sink, Path::new("mem.mcap"), false).unwrap();
        let ended = record(&mut w, 2)
            .and_then(|_| w.finish())
            .and_then(|mut s| {
                s.sync()
                    .map_err(|e| BagError::io(Path::new("mem.mcap"), "sync", e))
            });
        assert!(ended.is_err());
        let kept = bytes.lock().unwrap().clone();
        assert!(!kept.is_empty() && kept.len() <= 2_000, "{}", kept.len());
        // what was written is the recording's start: the MCAP magic and header
        assert_eq!(&kept[..8], b"\x89MCAP0\r\n");
    }

    /// The sink reports its position and refuses to seek anywhere else.
    #[test]
    fn only_the_position_is_known() {
        let (sink, _bytes, open) = shared(usize::MAX);
        open.send(()).unwrap();
        let mut s = SpoolSink::spawn(sink, 2).unwrap();
        s.write_all(b"abc").unwrap();
        assert_eq!(s.stream_position().unwrap(), 3);
        assert_eq!(s.seek(SeekFrom::Start(3)).unwrap(), 3);
        assert!(s.seek(SeekFrom::Start(0)).is_err());
        s.sync().unwrap();
    }
}
