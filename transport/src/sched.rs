//! What the kernel's scheduler did to the calling thread (`/proc/thread-self/schedstat`): its
//! time on a CPU and its time runnable but waiting for one, and its major page faults. An
//! answer that comes late either ran long, waited behind other threads of the machine, or
//! neither (the vCPU itself was held, or the thread slept, e.g. in a major fault); these
//! figures tell them apart. And [`set_realtime`]: a thread put ahead of every normal one on its
//! core, kernel threads included; [`lock_memory`]: no page of the process paged out.

use std::io::Read;

/// A thread's scheduler times so far, ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ThreadTimes {
    /// Time on a CPU.
    pub cpu_ns: u64,
    /// Time runnable, waiting on a run queue.
    pub waited_ns: u64,
    /// Page faults that had to wait for a read from disk (`getrusage`): the thread sleeps in
    /// each, neither on a CPU nor waiting for one. Code and other file pages that went unused
    /// for a while may have been paged out (DAMON's `pageout` scheme does that even with memory
    /// to spare); [`lock_memory`] keeps them in.
    pub major_faults: u64,
}

impl ThreadTimes {
    /// The calling thread's times, or `None` where the kernel does not keep them (not Linux,
    /// or a kernel without `CONFIG_SCHED_INFO`). No heap: the path and the text fit on the
    /// stack. The time on a CPU is the thread's CPU clock, exact to the call; schedstat's own
    /// figure for it lags a running thread by up to a scheduler tick (4 ms at HZ=250). Its
    /// waiting time is current whenever the thread runs (it grows only while it does not).
    pub fn now() -> Option<Self> {
        let mut f = std::fs::File::open("/proc/thread-self/schedstat").ok()?;
        let mut buf = [0u8; 96];
        let n = f.read(&mut buf).ok()?;
        let waited_ns = Self::parse(buf.get(..n)?)?.waited_ns;
        let t = rustix::time::clock_gettime(rustix::time::ClockId::ThreadCPUTime);
        let cpu_ns =
            u64::try_from(t.tv_sec).ok()?.checked_mul(1_000_000_000)?.checked_add(u64::try_from(t.tv_nsec).ok()?)?;
        Some(ThreadTimes { cpu_ns, waited_ns, major_faults: thread_major_faults()? })
    }

    /// `"<cpu ns> <waited ns> <time slices>\n"` (the fault count is not in it).
    fn parse(text: &[u8]) -> Option<Self> {
        let mut fields = text.split(|b| b.is_ascii_whitespace()).filter(|f| !f.is_empty());
        let mut number = || -> Option<u64> { std::str::from_utf8(fields.next()?).ok()?.parse().ok() };
        Some(ThreadTimes { cpu_ns: number()?, waited_ns: number()?, major_faults: 0 })
    }

    /// The times between `earlier` and `self`.
    pub fn since(self, earlier: Self) -> Self {
        ThreadTimes {
            cpu_ns: self.cpu_ns.saturating_sub(earlier.cpu_ns),
            waited_ns: self.waited_ns.saturating_sub(earlier.waited_ns),
            major_faults: self.major_faults.saturating_sub(earlier.major_faults),
        }
    }
}

/// The calling thread's major page faults so far.
fn thread_major_faults() -> Option<u64> {
    major_faults(libc::RUSAGE_THREAD)
}

/// The whole process's major page faults so far (every thread, since it started).
pub fn process_major_faults() -> Option<u64> {
    major_faults(libc::RUSAGE_SELF)
}

/// `getrusage(who)`'s count of major faults.
fn major_faults(who: libc::c_int) -> Option<u64> {
    // SAFETY: `rusage` is plain data, and `getrusage` fills the one it is given (RUSAGE_THREAD:
    // the calling thread, on Linux; RUSAGE_SELF: the process).
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: a valid pointer to an `rusage`.
    let rc = unsafe { libc::getrusage(who, &mut usage) };
    if rc == 0 { u64::try_from(usage.ru_majflt).ok() } else { None }
}

/// Why the process's memory could not be locked.
#[derive(Debug, thiserror::Error)]
#[error(
    "locking the process's memory (mlockall): {source} (it needs CAP_IPC_LOCK, or an RLIMIT_MEMLOCK \
     above what the process maps: `ulimit -l unlimited`)"
)]
pub struct LockMemoryError {
    source: std::io::Error,
}

/// Locks every page the process maps now and will map (`mlockall(MCL_CURRENT | MCL_FUTURE)`),
/// so that none is paged out: code that ran minutes ago is still in memory when it runs
/// again, instead of a read from disk in the middle of a plan (a major fault, milliseconds).
/// Pages are also faulted in as they are mapped, so the process's resident size grows to its
/// mapped size.
pub fn lock_memory() -> Result<(), LockMemoryError> {
    // SAFETY: a plain system call on the calling process.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 { Ok(()) } else { Err(LockMemoryError { source: std::io::Error::last_os_error() }) }
}

/// The `SCHED_FIFO` priorities Linux has.
pub const REALTIME_PRIORITIES: std::ops::RangeInclusive<u8> = 1..=99;

/// Why a thread could not be given a real-time priority.
#[derive(Debug, thiserror::Error)]
pub enum RealtimeError {
    #[error("SCHED_FIFO priority {0} is outside 1..=99")]
    OutOfRange(u8),
    #[error(
        "SCHED_FIFO priority {priority}: {source} (it needs CAP_SYS_NICE, or an RLIMIT_RTPRIO of at least {priority})"
    )]
    Refused { priority: u8, source: std::io::Error },
}

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1..=99): it then runs whenever
/// it is ready, ahead of every `SCHED_OTHER` thread of its core (the kernel's workers among
/// them, which on a `PREEMPT_NONE` kernel otherwise keep a core for milliseconds), until it
/// blocks. Only this thread: threads it starts later inherit it, threads already running do
/// not. A thread that never blocks starves its core but for the kernel's real-time throttling.
pub fn set_realtime(priority: u8) -> Result<(), RealtimeError> {
    // Thread id 0 is the calling thread (Linux schedules threads, not processes).
    set_priority_of(0, Some(priority))
}

/// The calling thread's id, as the kernel knows it: what [`set_priority_of`] takes.
pub fn thread_id() -> i32 {
    // SAFETY: `gettid` takes nothing and cannot fail.
    unsafe { libc::gettid() }
}

/// Puts thread `tid` (of this process, from [`thread_id`]; 0: the calling thread) under
/// `SCHED_FIFO` at `priority`, or back under the normal scheduler with `None`, whichever thread
/// calls. One system call and
/// no heap: cheap enough to raise a thread for each plan and lower it after.
pub fn set_priority_of(tid: i32, priority: Option<u8>) -> Result<(), RealtimeError> {
    let (policy, p) = match priority {
        Some(p) if REALTIME_PRIORITIES.contains(&p) => (libc::SCHED_FIFO, p),
        Some(p) => return Err(RealtimeError::OutOfRange(p)),
        None => (libc::SCHED_OTHER, 0),
    };
    let param = libc::sched_param { sched_priority: i32::from(p) };
    // SAFETY: a plain system call with a valid pointer to an initialised `sched_param`.
    let rc = unsafe { libc::sched_setscheduler(tid, policy, &param) };
    if rc == 0 { Ok(()) } else { Err(RealtimeError::Refused { priority: p, source: std::io::Error::last_os_error() }) }
}

/// Thread `tid`'s real-time priority: `Some(priority)` under `SCHED_FIFO`,
/// `None` under any other policy (or if the kernel will not say).
pub fn priority_of(tid: i32) -> Option<u8> {
    // SAFETY: plain system calls with a valid pointer to a `sched_param` they fill in.
    let mut param = libc::sched_param { sched_priority: 0 };
    let policy = unsafe { libc::sched_getscheduler(tid) };
    if policy != libc::SCHED_FIFO || unsafe { libc::sched_getparam(tid, &mut param) } != 0 {
        return None;
    }
    u8::try_from(param.sched_priority).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_kernels_format() {
        let t = ThreadTimes::parse(b"123456 7890 12\n");
        assert_eq!(t, Some(ThreadTimes { cpu_ns: 123456, waited_ns: 7890, major_faults: 0 }));
        assert_eq!(ThreadTimes::parse(b"12\n"), None);
        assert_eq!(ThreadTimes::parse(b"x 1 2"), None);
    }

    /// Touching pages of a file that are not in memory counts major faults on this thread.
    /// Where the kernel keeps the file's pages anyway (a file system in memory), there is
    /// nothing to check.
    #[test]
    fn counts_the_threads_major_faults() {
        use std::io::Write as _;
        use std::os::fd::AsRawFd as _;
        let Some(_) = ThreadTimes::now() else { return };
        const PAGES: usize = 64;
        let page = 4096;
        // Beside the test binary: on the build's file system, not a /tmp that may be in memory.
        let dir = std::env::current_exe().unwrap().parent().unwrap().to_path_buf();
        let path = dir.join(format!("major-faults-{}.bin", std::process::id()));
        let mut f = std::fs::File::create(&path).unwrap();
        f.write_all(&vec![7u8; PAGES * page]).unwrap();
        f.sync_all().unwrap();
        drop(f);
        let f = std::fs::File::open(&path).unwrap();
        // SAFETY: plain system calls on a file this test owns; the mapping is read only and
        // unmapped below, and only read through while mapped.
        unsafe {
            assert_eq!(libc::posix_fadvise(f.as_raw_fd(), 0, 0, libc::POSIX_FADV_DONTNEED), 0);
            let len = PAGES * page;
            let at = libc::mmap(std::ptr::null_mut(), len, libc::PROT_READ, libc::MAP_SHARED, f.as_raw_fd(), 0);
            assert_ne!(at, libc::MAP_FAILED);
            let mut resident = [0u8; PAGES];
            assert_eq!(libc::mincore(at, len, resident.as_mut_ptr()), 0);
            if resident.iter().all(|r| r & 1 == 0) {
                let before = ThreadTimes::now().unwrap();
                let mut sum = 0u64;
                for i in 0..PAGES {
                    sum += u64::from(std::ptr::read_volatile((at as *const u8).add(i * page)));
                }
                let after = ThreadTimes::now().unwrap();
                assert_eq!(sum, 7 * PAGES as u64);
                let faults = after.since(before).major_faults;
                assert!((1..=PAGES as u64).contains(&faults), "{faults} major faults for {PAGES} pages read from disk");
            }
            libc::munmap(at, len);
        }
        let _ = std::fs::remove_file(&path);
    }

    /// Spinning 20 ms adds about that much CPU time; sleeping adds none. Where the kernel keeps
    /// no such times (not Linux), there is nothing to check.
    #[test]
    fn counts_the_threads_own_cpu_time() {
        let Some(a) = ThreadTimes::now() else { return };
        let t0 = std::time::Instant::now();
        while t0.elapsed() < std::time::Duration::from_millis(20) {
            std::hint::spin_loop();
        }
        let Some(b) = ThreadTimes::now() else { panic!("read once, then not") };
        let spun = b.since(a);
        let wall = t0.elapsed().as_nanos() as u64;
        // Spinning, the thread was on a CPU or waiting for one the whole time, but for what the
        // host took (steal, which it does not count): a wide margin for a shared host.
        assert!(spun.cpu_ns + spun.waited_ns >= wall / 10, "{spun:?} over {wall} ns");
        assert!(spun.cpu_ns <= wall + 5_000_000, "{spun:?} over {wall} ns");
        std::thread::sleep(std::time::Duration::from_millis(20));
        let Some(c) = ThreadTimes::now() else { panic!("read, then not") };
        assert!(c.since(b).cpu_ns < 10_000_000, "sleeping 20 ms counted {:?}", c.since(b));
    }
}
