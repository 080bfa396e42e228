//! The episode log: every request and its answer, for the learner.
//!
//! The planning thread hands a record over without waiting and without allocating: it takes a
//! preallocated slot from a free list (`crossbeam_queue::ArrayQueue`, lock-free), copies the
//! request's snapshot and the plan into it, and pushes it to the writer thread. When no slot is
//! free the record is dropped and counted. The writer encodes each record with postcard and
//! appends it to the current segment file as `[len: u32 LE][crc32: u32 LE][payload]`; segments
//! rotate at a size cap, and the oldest are removed once the total passes another (counted).
//! On shutdown the writer drains the queue and fsyncs: no record that was handed over is lost.
//! A full segment is fsynced by a thread of its own while the writer goes on in the next one:
//! 64 MiB take ~75 ms to reach the disk here; at replay speed (~150 requests a second) some 11
//! records arrive meanwhile, near the default 16 slots, and a full-speed replay of the train
//! split dropped 52 of 41 495 records while the writer waited (none since).
//!
//! The writer works when a plan starts ([`LogHandle::kick`]), not whenever it likes: encoding
//! and writing one paper-workload record (217 KB) takes ~85 µs of CPU, and a burst that falls
//! on the moment an answer is sent delays the client's wake-up by as much (on 2 cores it made
//! the transport's p99 ~300 µs instead of ~80). At the start of a plan the answer is
//! milliseconds away. When no plan has started for [`QUIET`] it writes anyway.
//!
//! [`LogReader`] yields every whole record in order and stops at a torn or corrupt tail (a crash
//! mid-write), reporting where; on a log that is still growing it can be polled again from where
//! it stopped. Because requests carry the ego state, the records of one `stream` hold that
//! vehicle's driven trajectory.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::thread::{self, JoinHandle, Thread};
use std::time::Duration;

use bytemuck::Zeroable;
use crossbeam_queue::ArrayQueue;
use ipc_types::{Plan, Snapshot};
use serde::{Deserialize, Serialize};

/// The first bytes of every segment.
const MAGIC: &[u8; 8] = b"PLNLOG\x01\n";
/// Longest record accepted by the reader (a full snapshot encodes to well under this).
const MAX_RECORD: usize = 8 << 20;

/// What a record says besides the snapshot and the plan.
#[derive(Debug, Clone, Copy, PartialEq, Default, Zeroable, Serialize, Deserialize)]
pub struct RecordHeader {
    /// The request's stream (vehicle).
    pub stream: u64,
    /// When the service received it, on `ipc_types::monotonic_ns`.
    pub received_ns: u64,
    pub budget_us: u64,
    /// `ipc_types::PlanOutcome` code of the answer.
    pub outcome: u8,
    /// Microseconds from receipt to the answer being sent.
    pub service_us: f64,
}

/// One logged request and its answer (the plan is zeroed unless the outcome is `planned`).
#[derive(Debug, Clone)]
pub struct Record {
    pub header: RecordHeader,
    pub snapshot: Box<Snapshot>,
    pub plan: Box<Plan>,
}

/// A preallocated record, handed from the planning thread to the writer.
#[derive(Clone, Copy, Zeroable)]
pub struct Slot {
    pub header: RecordHeader,
    pub snapshot: Snapshot,
    pub plan: Plan,
}

/// Caps of the log.
#[derive(Debug, Clone)]
pub struct Limits {
    /// A segment is closed once it holds this many bytes.
    pub segment_bytes: u64,
    /// The oldest segments are removed while all of them hold more than this.
    pub total_bytes: u64,
    /// Records that can wait for the writer (each slot is ~350 KB).
    pub slots: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits { segment_bytes: 64 << 20, total_bytes: 1 << 30, slots: 16 }
    }
}

/// Counters, readable from any thread.
#[derive(Debug, Default)]
pub struct LogCounters {
    pub written: AtomicU64,
    pub dropped: AtomicU64,
    pub segments_removed: AtomicU64,
    pub write_errors: AtomicU64,
}

struct Shared {
    free: ArrayQueue<Box<Slot>>,
    full: ArrayQueue<Box<Slot>>,
    stop: AtomicBool,
    counters: LogCounters,
    /// When the last plan started ([`LogHandle::kick`]), on `monotonic_ns`; 0 before any.
    last_kick_ns: AtomicU64,
}

/// How often the writer looks for records when not woken.
pub const WRITER_PERIOD: Duration = Duration::from_millis(10);
/// With no plan started for this long, the writer writes without waiting for one.
pub const QUIET: Duration = Duration::from_millis(20);

/// The writer starts the disk write of every this many bytes as it goes (`sync_file_range`,
/// without waiting), so that the fsync of a full segment finds little left to do. The fsync of
/// a whole 16 MiB segment (the bench's size) held a CPU for up to 1.6 ms in the kernel, in one
/// piece (`PREEMPT_NONE`), and a client woken on that core waited behind it; with this, the
/// fsync thread's longest stretch was 0.18 ms (`bench/README.md`).
pub const WRITE_BEHIND: u64 = 1 << 20;

/// The planning thread's end of the log.
pub struct LogHandle {
    shared: Arc<Shared>,
    writer: Thread,
    join: Option<JoinHandle<()>>,
}

/// Why the log could not start.
#[derive(Debug, thiserror::Error)]
#[error("log directory {path}: {source}")]
pub struct LogError {
    pub path: PathBuf,
    pub source: io::Error,
}

impl LogHandle {
    /// Starts the writer thread over `dir` (created if need be); a new segment follows the
    /// existing ones.
    pub fn start(dir: &Path, limits: Limits) -> Result<Self, LogError> {
        let err = |source| LogError { path: dir.to_path_buf(), source };
        fs::create_dir_all(dir).map_err(err)?;
        let next = segments(dir).map_err(err)?.last().map_or(0, |s| s.0 + 1);
        let slots = limits.slots.max(1);
        let shared = Arc::new(Shared {
            free: ArrayQueue::new(slots),
            full: ArrayQueue::new(slots),
            stop: AtomicBool::new(false),
            counters: LogCounters::default(),
            last_kick_ns: AtomicU64::new(0),
        });
        for _ in 0..slots {
            // Cannot fail: the queue holds exactly `slots`.
            let _ = shared.free.push(bytemuck::zeroed_box::<Slot>());
        }
        let mut writer = Writer::new(dir.to_path_buf(), next, limits).map_err(err)?;
        let sh = shared.clone();
        let join = thread::Builder::new().name("episode-log".into()).spawn(move || writer.run(&sh)).map_err(err)?;
        Ok(LogHandle { shared, writer: join.thread().clone(), join: Some(join) })
    }

    /// Hands a record over: `fill` writes it into a free slot. `false` (and counted as dropped)
    /// if the writer is behind and no slot is free. Never waits, never allocates.
    ///
    /// The writer is woken here only once half the slots are full (it is woken when a plan
    /// starts, [`Self::kick`], and looks by itself every [`WRITER_PERIOD`]): a wake-up after an
    /// answer would take a core from the client just as it wakes.
    pub fn enqueue(&self, fill: impl FnOnce(&mut Slot)) -> bool {
        let Some(mut slot) = self.shared.free.pop() else {
            self.shared.counters.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        };
        fill(&mut slot);
        // Cannot be full: as many slots as places.
        let _ = self.shared.full.push(slot);
        if 2 * self.shared.full.len() >= self.shared.full.capacity() {
            self.writer.unpark();
        }
        true
    }

    /// Says that a plan is starting: the writer writes what is waiting now, while the answer is
    /// milliseconds away, rather than when it may be sent. Never waits, never allocates.
    pub fn kick(&self) {
        self.shared.last_kick_ns.store(ipc_types::monotonic_ns(), Ordering::Release);
        if !self.shared.full.is_empty() {
            self.writer.unpark();
        }
    }

    pub fn counters(&self) -> &LogCounters {
        &self.shared.counters
    }

    /// Writes everything handed over, fsyncs and stops the writer.
    pub fn close(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        self.writer.unpark();
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

impl Drop for LogHandle {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Segment files in `dir`, oldest first: `segment-<n>.log`.
pub fn segments(dir: &Path) -> io::Result<Vec<(u64, PathBuf)>> {
    let mut out = Vec::new();
    for entry in fs::read_dir(dir)? {
        let path = entry?.path();
        let n = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("segment-"))
            .and_then(|n| n.strip_suffix(".log"))
            .and_then(|n| n.parse::<u64>().ok());
        if let Some(n) = n {
            out.push((n, path));
        }
    }
    out.sort();
    Ok(out)
}

/// Whether the writer writes now: on shutdown, when half the slots are full (behind: better a
/// late answer than a dropped record), when a plan has started since it last looked, or when
/// none has for [`QUIET`] (refusals only, or no requests).
fn write_now(stop: bool, waiting: usize, slots: usize, kicked: bool, since_kick: Duration) -> bool {
    stop || 2 * waiting >= slots || kicked || since_kick >= QUIET
}

fn segment_path(dir: &Path, n: u64) -> PathBuf {
    dir.join(format!("segment-{n:08}.log"))
}

struct Writer {
    dir: PathBuf,
    limits: Limits,
    seq: u64,
    /// Written one whole record at a time, from `buf` (no buffer of its own: a new segment
    /// would allocate one, and a record is one write anyway).
    file: File,
    bytes: u64,
    /// Where the disk write was last started up to ([`WRITE_BEHIND`]).
    started: u64,
    /// The record being written, `[len][crc]` and payload, kept from record to record.
    buf: Vec<u8>,
    /// Where full segments go to be fsynced ([`Syncer`]).
    syncer: Option<Syncer>,
}

/// The thread that fsyncs full segments, so that the writer need not wait for the disk.
struct Syncer {
    to: mpsc::Sender<File>,
    join: JoinHandle<()>,
}

impl Syncer {
    /// `None` if the thread cannot be started (the writer then fsyncs itself).
    fn start(shared: Arc<Shared>) -> Option<Self> {
        let (to, from) = mpsc::channel::<File>();
        let join = thread::Builder::new()
            .name("episode-log-sync".into())
            .spawn(move || {
                for f in from {
                    if f.sync_all().is_err() {
                        shared.counters.write_errors.fetch_add(1, Ordering::Relaxed);
                    }
                }
            })
            .ok()?;
        Some(Syncer { to, join })
    }

    /// Waits until every segment handed over is on disk.
    fn finish(self) {
        drop(self.to);
        let _ = self.join.join();
    }
}

impl Writer {
    fn new(dir: PathBuf, seq: u64, limits: Limits) -> io::Result<Self> {
        let file = Self::open(&dir, seq)?;
        Ok(Writer {
            dir,
            limits,
            seq,
            file,
            bytes: MAGIC.len() as u64,
            started: 0,
            buf: Vec::with_capacity(64 << 10),
            syncer: None,
        })
    }

    fn open(dir: &Path, seq: u64) -> io::Result<File> {
        let mut f = OpenOptions::new().create_new(true).write(true).open(segment_path(dir, seq))?;
        f.write_all(MAGIC)?;
        Ok(f)
    }

    fn run(&mut self, sh: &Arc<Shared>) {
        self.syncer = Syncer::start(sh.clone());
        // Segments left by an earlier run count towards the cap.
        self.enforce_total(sh);
        // The start of the last plan the writer has seen (plans are milliseconds apart, so a new
        // start is a new time).
        let mut seen_kick_ns = 0;
        loop {
            let kick_ns = sh.last_kick_ns.load(Ordering::Acquire);
            if !Self::due(sh, kick_ns, seen_kick_ns) {
                thread::park_timeout(WRITER_PERIOD);
                continue;
            }
            seen_kick_ns = kick_ns;
            while let Some(slot) = sh.full.pop() {
                match self.write(&slot) {
                    Ok(()) => sh.counters.written.fetch_add(1, Ordering::Relaxed),
                    Err(_) => sh.counters.write_errors.fetch_add(1, Ordering::Relaxed),
                };
                let _ = sh.free.push(slot);
                // Checked after every record, not every burst: a writer that fell behind would
                // otherwise put a whole queue of records past the segment's size.
                self.rotate_if_full(sh);
            }
            if sh.stop.load(Ordering::Acquire) && sh.full.is_empty() {
                let _ = self.file.sync_all();
                if let Some(s) = self.syncer.take() {
                    s.finish();
                }
                return;
            }
            if sh.full.is_empty() {
                thread::park_timeout(WRITER_PERIOD);
            }
        }
    }

    /// [`write_now`] on the shared state: `kick_ns` is the last plan's start now, `seen_kick_ns`
    /// the one the writer saw when it last wrote.
    fn due(sh: &Shared, kick_ns: u64, seen_kick_ns: u64) -> bool {
        write_now(
            sh.stop.load(Ordering::Acquire),
            sh.full.len(),
            sh.full.capacity(),
            kick_ns != seen_kick_ns,
            Duration::from_nanos(ipc_types::monotonic_ns().saturating_sub(kick_ns)),
        )
    }

    fn write(&mut self, slot: &Slot) -> io::Result<()> {
        // `[len u32][crc32 u32]` in front of the payload, so that a record is one write (a
        // reader of the growing log sees it whole, or a torn tail it waits on).
        self.buf.clear();
        self.buf.extend_from_slice(&[0; 8]);
        encode(slot, &mut self.buf).map_err(|e| io::Error::other(e.to_string()))?;
        let payload = &self.buf[8..];
        let (len, crc) = ((payload.len() as u32).to_le_bytes(), crc32fast::hash(payload).to_le_bytes());
        self.buf[..4].copy_from_slice(&len);
        self.buf[4..8].copy_from_slice(&crc);
        self.file.write_all(&self.buf)?;
        self.bytes += self.buf.len() as u64;
        if self.bytes - self.started >= WRITE_BEHIND {
            start_writing(&self.file, self.started, self.bytes - self.started);
            self.started = self.bytes;
        }
        Ok(())
    }

    /// A segment holds at most `segment_bytes` plus one record; the log at most `total_bytes`
    /// plus the segment being written.
    fn rotate_if_full(&mut self, sh: &Shared) {
        if self.bytes >= self.limits.segment_bytes {
            match self.rotate() {
                Ok(()) => self.enforce_total(sh),
                Err(_) => _ = sh.counters.write_errors.fetch_add(1, Ordering::Relaxed),
            }
        }
    }

    fn rotate(&mut self) -> io::Result<()> {
        let next = Self::open(&self.dir, self.seq + 1)?;
        let full = std::mem::replace(&mut self.file, next);
        self.seq += 1;
        self.bytes = MAGIC.len() as u64;
        self.started = 0;
        match &self.syncer {
            Some(s) => {
                if let Err(mpsc::SendError(f)) = s.to.send(full) {
                    f.sync_all()?;
                }
            }
            None => full.sync_all()?,
        }
        Ok(())
    }

    fn enforce_total(&mut self, sh: &Shared) {
        let Ok(all) = segments(&self.dir) else { return };
        let sizes: Vec<(u64, PathBuf, u64)> = all
            .into_iter()
            .map(|(n, p)| {
                let len = fs::metadata(&p).map_or(0, |m| m.len());
                (n, p, len)
            })
            .collect();
        let mut total: u64 = sizes.iter().map(|s| s.2).sum();
        for (n, path, len) in sizes {
            if total <= self.limits.total_bytes || n == self.seq {
                break;
            }
            if fs::remove_file(&path).is_ok() {
                total -= len;
                sh.counters.segments_removed.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// Starts writing bytes `from..from + len` of `f` to the disk without waiting for them (Linux's
/// `sync_file_range(SYNC_FILE_RANGE_WRITE)`; elsewhere nothing). Only a hint: durability is the
/// segment's fsync, which still follows, so a failure here is ignored.
fn start_writing(f: &File, from: u64, len: u64) {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        let (Ok(from), Ok(len)) = (i64::try_from(from), i64::try_from(len)) else { return };
        // SAFETY: a plain system call on a descriptor this `File` owns and keeps open.
        let _ = unsafe { libc::sync_file_range(f.as_raw_fd(), from, len, libc::SYNC_FILE_RANGE_WRITE) };
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (f, from, len);
}

/// `header`, snapshot and plan, each postcard-encoded, one after the other.
fn encode(slot: &Slot, out: &mut Vec<u8>) -> postcard::Result<()> {
    // Straight into `out`, whose capacity the writer keeps: a vector per part would be allocated
    // and grown (to ~200 KB for the snapshot) for every record.
    let buf = std::mem::take(out);
    let buf = postcard::to_extend(&slot.header, buf)?;
    let buf = postcard::to_extend(&slot.snapshot, buf)?;
    *out = postcard::to_extend(&slot.plan, buf)?;
    Ok(())
}

fn decode(payload: &[u8]) -> Result<Record, String> {
    let (header, rest): (RecordHeader, _) = postcard::take_from_bytes(payload).map_err(|e| e.to_string())?;
    let mut de = postcard::Deserializer::from_bytes(rest);
    let snapshot = Snapshot::decode_boxed(&mut de).map_err(|e| e.to_string())?;
    let rest = de.finalize().map_err(|e| e.to_string())?;
    let mut plan = Plan::new_boxed();
    let mut de = postcard::Deserializer::from_bytes(rest);
    serde::Deserialize::deserialize_in_place(&mut de, &mut *plan).map_err(|e| e.to_string())?;
    Ok(Record { header, snapshot, plan })
}

/// Where a reader is: a segment and a byte offset in it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default, Serialize, Deserialize)]
pub struct Position {
    pub segment: u64,
    pub offset: u64,
}

/// Where a reader stopped short of the end of a segment, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Tail {
    pub at: Position,
    pub path: PathBuf,
    pub reason: String,
}

/// Reads a log directory from a position on.
pub struct LogReader {
    dir: PathBuf,
    at: Position,
    /// Torn or corrupt places met so far (in segments that were then left behind, and the last
    /// place where the newest segment stops being whole).
    pub tails: Vec<Tail>,
}

impl LogReader {
    pub fn new(dir: &Path, from: Position) -> Self {
        LogReader { dir: dir.to_path_buf(), at: from, tails: Vec::new() }
    }

    /// The position after the last record read.
    pub fn position(&self) -> Position {
        self.at
    }

    /// The next whole record, or `None` when there is none (yet): at the end of the newest
    /// segment, or at a torn or corrupt tail there, which is recorded in [`Self::tails`] and
    /// retried on the next call (a writer may still complete it). A torn place in an older
    /// segment is recorded and skipped: that segment will not grow.
    pub fn next_record(&mut self) -> io::Result<Option<Record>> {
        loop {
            let all = segments(&self.dir)?;
            let Some(idx) = all.iter().position(|(n, _)| *n >= self.at.segment) else { return Ok(None) };
            let (n, path) = all[idx].clone();
            if n != self.at.segment {
                self.at = Position { segment: n, offset: 0 };
            }
            let newest = idx + 1 == all.len();
            match read_at(&path, self.at.offset)? {
                Read1::Record(r, next) => {
                    self.at.offset = next;
                    return Ok(Some(r));
                }
                Read1::End if newest => return Ok(None),
                Read1::End => self.at = Position { segment: n + 1, offset: 0 },
                Read1::Bad(reason) => {
                    let tail = Tail { at: self.at, path: path.clone(), reason };
                    if self.tails.last() != Some(&tail) {
                        self.tails.push(tail);
                    }
                    if newest {
                        return Ok(None);
                    }
                    self.at = Position { segment: n + 1, offset: 0 };
                }
            }
        }
    }

    /// Every whole record from here to the end.
    pub fn read_to_end(&mut self) -> io::Result<Vec<Record>> {
        let mut out = Vec::new();
        while let Some(r) = self.next_record()? {
            out.push(r);
        }
        Ok(out)
    }
}

enum Read1 {
    Record(Record, u64),
    End,
    Bad(String),
}

fn read_at(path: &Path, offset: u64) -> io::Result<Read1> {
    let mut f = File::open(path)?;
    let len = f.metadata()?.len();
    let offset = if offset == 0 {
        let mut magic = [0u8; 8];
        if len < MAGIC.len() as u64 {
            return Ok(if len == 0 { Read1::End } else { Read1::Bad("short segment header".into()) });
        }
        f.read_exact(&mut magic)?;
        if &magic != MAGIC {
            return Ok(Read1::Bad("not a log segment".into()));
        }
        MAGIC.len() as u64
    } else {
        offset
    };
    if offset >= len {
        return Ok(Read1::End);
    }
    if len - offset < 8 {
        return Ok(Read1::Bad(format!("{} bytes of a record header", len - offset)));
    }
    f.seek(SeekFrom::Start(offset))?;
    let mut head = [0u8; 8];
    f.read_exact(&mut head)?;
    let n = u32::from_le_bytes([head[0], head[1], head[2], head[3]]) as usize;
    let crc = u32::from_le_bytes([head[4], head[5], head[6], head[7]]);
    if n > MAX_RECORD {
        return Ok(Read1::Bad(format!("record length {n}")));
    }
    if len - offset - 8 < n as u64 {
        return Ok(Read1::Bad(format!("{} of {n} bytes of a record", len - offset - 8)));
    }
    let mut payload = vec![0u8; n];
    f.read_exact(&mut payload)?;
    if crc32fast::hash(&payload) != crc {
        return Ok(Read1::Bad("checksum mismatch".into()));
    }
    match decode(&payload) {
        Ok(r) => Ok(Read1::Record(r, offset + 8 + n as u64)),
        Err(e) => Ok(Read1::Bad(format!("undecodable record: {e}"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("planner-log-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn the_writer_writes_when_a_plan_starts_not_when_an_answer_may_be_due() {
        let ms = Duration::from_millis;
        // Plans streaming (the last started 5 ms ago, none since the writer looked): it waits.
        assert!(!write_now(false, 3, 16, false, ms(5)));
        assert!(!write_now(false, 7, 16, false, QUIET - ms(1)));
        // A plan has just started: its answer is milliseconds away.
        assert!(write_now(false, 1, 16, true, ms(0)));
        // Behind (half the slots full), shutting down, or no plan started for QUIET.
        assert!(write_now(false, 8, 16, false, ms(5)));
        assert!(write_now(true, 1, 16, false, ms(5)));
        assert!(write_now(false, 1, 16, false, QUIET));
    }

    fn fill(slot: &mut Slot, i: u64) {
        slot.header = RecordHeader { stream: 7, received_ns: i, budget_us: 5000, outcome: 0, service_us: i as f64 };
        slot.snapshot = Snapshot::zeroed();
        slot.snapshot.layout_version = ipc_types::LAYOUT_VERSION;
        slot.snapshot.sequence = i;
        slot.snapshot.ego.x = i as f64 * 1.5;
        slot.plan = Plan::default();
        slot.plan.sequence = i;
    }

    #[test]
    fn every_record_handed_over_is_read_back_in_order() {
        let dir = scratch("roundtrip");
        let log = LogHandle::start(&dir, Limits { slots: 4, ..Limits::default() }).unwrap();
        let mut accepted = 0;
        for i in 0..200 {
            if log.enqueue(|s| fill(s, i)) {
                accepted += 1;
            } else {
                thread::sleep(Duration::from_millis(1));
            }
        }
        let dropped = log.counters().dropped.load(Ordering::Relaxed);
        log.close();
        let records = LogReader::new(&dir, Position::default()).read_to_end().unwrap();
        assert_eq!(records.len(), accepted, "{dropped} dropped");
        assert_eq!(records.len() as u64 + dropped, 200);
        let seqs: Vec<u64> = records.iter().map(|r| r.snapshot.sequence).collect();
        assert!(seqs.windows(2).all(|w| w[0] < w[1]), "in order");
        for r in &records {
            assert_eq!(r.snapshot.ego.x, r.snapshot.sequence as f64 * 1.5);
            assert_eq!(r.plan.sequence, r.snapshot.sequence);
            assert_eq!(r.header.stream, 7);
        }
        let _ = fs::remove_dir_all(&dir);
    }

    /// Past [`WRITE_BEHIND`] bytes the writer starts the disk write as it goes; every record is
    /// still read back whole, in two segments and across the rotation.
    #[test]
    fn records_past_the_write_behind_stride_are_read_back_whole() {
        let dir = scratch("write-behind");
        let mut buf = Vec::new();
        let mut slot: Box<Slot> = bytemuck::zeroed_box();
        fill(&mut slot, 0);
        encode(&slot, &mut buf).unwrap();
        let per_record = 8 + buf.len() as u64;
        let n = (3 * WRITE_BEHIND / per_record + 1) as usize;
        let limits = Limits { segment_bytes: 2 * WRITE_BEHIND, total_bytes: 1 << 30, slots: 16 };
        let log = LogHandle::start(&dir, limits).unwrap();
        for i in 0..n {
            while !log.enqueue(|s| fill(s, i as u64)) {
                thread::sleep(Duration::from_millis(1));
            }
        }
        log.close();
        assert_eq!(segments(&dir).unwrap().len(), 2, "{n} records of {per_record} bytes");
        let records = LogReader::new(&dir, Position::default()).read_to_end().unwrap();
        assert_eq!(records.len(), n);
        assert!(records.iter().enumerate().all(|(i, r)| r.snapshot.sequence == i as u64));
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_torn_tail_stops_the_reader_where_it_starts_and_the_rest_is_read() {
        let dir = scratch("torn");
        let log = LogHandle::start(&dir, Limits::default()).unwrap();
        for i in 0..10 {
            while !log.enqueue(|s| fill(s, i)) {
                thread::sleep(Duration::from_millis(1));
            }
        }
        log.close();
        let (_, path) = segments(&dir).unwrap().pop().unwrap();
        let whole = fs::read(&path).unwrap();
        let mut reader = LogReader::new(&dir, Position::default());
        let all = reader.read_to_end().unwrap();
        assert_eq!(all.len(), 10);
        let end = reader.position();
        // Cut the last record in half, as a crash mid-write leaves it.
        let mut r = LogReader::new(&dir, Position::default());
        for _ in 0..9 {
            r.next_record().unwrap().unwrap();
        }
        let ninth_end = r.position().offset;
        let cut = (ninth_end + end.offset) / 2;
        fs::write(&path, &whole[..cut as usize]).unwrap();
        let mut reader = LogReader::new(&dir, Position::default());
        assert_eq!(reader.read_to_end().unwrap().len(), 9);
        assert_eq!(reader.position().offset, ninth_end);
        assert_eq!(reader.tails.len(), 1);
        assert_eq!(reader.tails[0].at.offset, ninth_end);
        // A flipped byte in record 5: records 0–4 are read, the tail is reported there.
        let mut bad = whole.clone();
        let mut r = LogReader::new(&dir, Position::default());
        fs::write(&path, &whole).unwrap();
        for _ in 0..5 {
            r.next_record().unwrap().unwrap();
        }
        let fifth = r.position().offset as usize;
        bad[fifth + 20] ^= 0x40;
        fs::write(&path, &bad).unwrap();
        let mut reader = LogReader::new(&dir, Position::default());
        assert_eq!(reader.read_to_end().unwrap().len(), 5);
        assert!(reader.tails[0].reason.contains("checksum"), "{:?}", reader.tails);
        // The writer completes the torn record: the reader goes on from where it stopped.
        fs::write(&path, &whole[..cut as usize]).unwrap();
        let mut reader = LogReader::new(&dir, Position::default());
        assert_eq!(reader.read_to_end().unwrap().len(), 9);
        fs::write(&path, &whole).unwrap();
        assert_eq!(reader.read_to_end().unwrap().len(), 1);
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn segments_rotate_and_the_oldest_go_past_the_total_cap() {
        let dir = scratch("rotate");
        let limits = Limits { segment_bytes: 2_000, total_bytes: 6_000, slots: 4 };
        let log = LogHandle::start(&dir, limits).unwrap();
        for i in 0..60 {
            while !log.enqueue(|s| fill(s, i)) {
                thread::sleep(Duration::from_millis(1));
            }
        }
        let removed = {
            log.close();
            segments(&dir).unwrap()
        };
        let sizes: Vec<u64> = removed.iter().map(|(_, p)| fs::metadata(p).unwrap().len()).collect();
        let total: u64 = sizes.iter().sum();
        assert!(removed.len() >= 2, "rotated: {removed:?}");
        // Each segment past its size by less than one record, however far the writer fell
        // behind; the whole log past the cap by less than one segment.
        let mut buf = Vec::new();
        let mut slot: Box<Slot> = bytemuck::zeroed_box();
        fill(&mut slot, 0);
        encode(&slot, &mut buf).unwrap();
        let record = 8 + buf.len() as u64;
        assert!(sizes.iter().all(|&n| n < 2_000 + record), "{sizes:?}, records of {record} bytes");
        assert!(total < 6_000 + 2_000 + record, "{total} bytes left");
        // The newest records survive, in order.
        let records = LogReader::new(&dir, Position::default()).read_to_end().unwrap();
        assert_eq!(records.last().unwrap().snapshot.sequence, 59);
        assert!(records.len() < 60);
        let _ = fs::remove_dir_all(&dir);
    }
}
