//! The links, for the binaries (the only module that does I/O): a serial device in raw mode
//! (the unit's USB CDC port, `/dev/ttyACM*`), a pseudo-terminal standing in for it, and UDP.
//! Raw termios and `openpty` through `libc`.

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::path::Path;
use std::time::Duration;

/// Puts a terminal into raw mode (no echo, no line discipline, 8N1, non-canonical, reads
/// return what is there) — `cfmakeraw`; for a USB CDC device the baud rate is ignored.
pub fn set_raw(fd: RawFd) -> io::Result<()> {
    // SAFETY: termios is plain data; tcgetattr fills it for a valid fd or fails.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(fd, &mut t) != 0 {
            return Err(io::Error::last_os_error());
        }
        libc::cfmakeraw(&mut t);
        t.c_cflag |= libc::CLOCAL | libc::CREAD;
        t.c_cc[libc::VMIN] = 0;
        t.c_cc[libc::VTIME] = 0;
        libc::cfsetispeed(&mut t, libc::B4000000);
        libc::cfsetospeed(&mut t, libc::B4000000);
        if libc::tcsetattr(fd, libc::TCSANOW, &t) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(())
}

fn set_nonblocking(fd: RawFd) -> io::Result<()> {
    // SAFETY: fcntl on a valid fd.
    unsafe {
        let fl = libc::fcntl(fd, libc::F_GETFL);
        if fl < 0 || libc::fcntl(fd, libc::F_SETFL, fl | libc::O_NONBLOCK) < 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(())
}

/// A pseudo-terminal pair: the unit side (master) and the path of the host side (slave), e.g.
/// `/dev/pts/3`, which the bridge opens as it would `/dev/ttyACM0`.
pub struct Pty {
    /// The unit's end.
    pub master: OwnedFd,
    /// Kept open so that the master does not see a hang-up while no host is attached.
    _slave: OwnedFd,
    /// Path of the host's end.
    pub path: String,
}

impl Pty {
    /// Opens a pty, both ends raw; the master non-blocking.
    pub fn open() -> io::Result<Pty> {
        let (mut m, mut s): (libc::c_int, libc::c_int) = (-1, -1);
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: out-pointers to locals; name has room for any pts path.
        let r = unsafe {
            libc::openpty(
                &mut m,
                &mut s,
                name.as_mut_ptr(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        if r != 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: openpty returned two fresh fds we now own.
        let (master, slave) = unsafe { (OwnedFd::from_raw_fd(m), OwnedFd::from_raw_fd(s)) };
        // SAFETY: openpty wrote a NUL-terminated name.
        let path = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
            .to_string_lossy()
            .into_owned();
        set_raw(slave.as_raw_fd())?;
        set_raw(master.as_raw_fd())?;
        set_nonblocking(master.as_raw_fd())?;
        Ok(Pty {
            master,
            _slave: slave,
            path,
        })
    }
}

/// Opens a serial device (or a pty's host end) read-write in raw mode, without making it the
/// controlling terminal, and discards what was buffered before.
pub fn open_serial(path: &Path) -> io::Result<OwnedFd> {
    let c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes())
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "NUL in path"))?;
    // SAFETY: a valid C string.
    let fd = unsafe { libc::open(c.as_ptr(), libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC) };
    if fd < 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: a fresh fd we own.
    let fd = unsafe { OwnedFd::from_raw_fd(fd) };
    set_raw(fd.as_raw_fd())?;
    // SAFETY: valid fd.
    unsafe { libc::tcflush(fd.as_raw_fd(), libc::TCIOFLUSH) };
    Ok(fd)
}

/// Waits until `fd` is readable or `timeout` passes (ns resolution, `ppoll`). Returns whether
/// it is readable (or hung up / in error: the following read tells which).
pub fn wait_readable(fd: RawFd, timeout: Duration) -> io::Result<bool> {
    let mut p = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: one pollfd, a valid timespec.
    let r = unsafe { libc::ppoll(&mut p, 1, &ts, std::ptr::null()) };
    if r < 0 {
        let e = io::Error::last_os_error();
        if e.kind() == io::ErrorKind::Interrupted {
            return Ok(false);
        }
        return Err(e);
    }
    Ok(r > 0)
}

/// Reads what is available. `Ok(0)` means end of file / hang-up; `WouldBlock` means nothing.
pub fn read_fd(fd: RawFd, buf: &mut [u8]) -> io::Result<usize> {
    // SAFETY: buf is valid for buf.len() bytes.
    let r = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
    if r < 0 {
        let e = io::Error::last_os_error();
        // A pty whose other end closed reads EIO: that is a hang-up.
        if e.raw_os_error() == Some(libc::EIO) {
            return Ok(0);
        }
        return Err(e);
    }
    Ok(r as usize)
}

/// Writes all of `data`; on a non-blocking fd whose buffer is full the rest is dropped and
/// `Ok(false)` returned (a unit with no host reading drops frames, as a USB device would).
pub fn write_all_fd(fd: RawFd, mut data: &[u8]) -> io::Result<bool> {
    while !data.is_empty() {
        // SAFETY: data is valid for data.len() bytes.
        let r = unsafe { libc::write(fd, data.as_ptr().cast(), data.len()) };
        if r < 0 {
            let e = io::Error::last_os_error();
            match e.kind() {
                io::ErrorKind::Interrupted => continue,
                io::ErrorKind::WouldBlock => return Ok(false),
                _ => return Err(e),
            }
        }
        data = &data[r as usize..];
    }
    Ok(true)
}

/// Sets this thread's timer slack to 1 ns so that sleeps and `ppoll` wake on time (the default
/// 50 µs slack is a twentieth of a 1 kHz tick). Best effort.
pub fn tight_timer_slack() {
    // SAFETY: prctl with an integer argument.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
}

/// A seeded byte corrupter for fault tests: flips one random bit of a byte with probability
/// `p` (SplitMix64).
#[derive(Debug, Clone)]
pub struct Corrupter {
    p: f64,
    state: u64,
    /// Bytes corrupted so far.
    pub corrupted: u64,
}

impl Corrupter {
    /// Probability `p` per byte, seed `seed`.
    pub fn new(p: f64, seed: u64) -> Self {
        Corrupter {
            p,
            state: seed,
            corrupted: 0,
        }
    }

    fn next(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Corrupts `data` in place; returns whether any byte was changed.
    pub fn apply(&mut self, data: &mut [u8]) -> bool {
        if self.p <= 0.0 {
            return false;
        }
        let mut hit = false;
        for b in data.iter_mut() {
            let r = self.next();
            if ((r >> 11) as f64) / ((1u64 << 53) as f64) < self.p {
                *b ^= 1 << (r & 7);
                self.corrupted += 1;
                hit = true;
            }
        }
        hit
    }
}

/// Puts the calling thread (and the threads it creates afterwards, which inherit it) under
/// `SCHED_FIFO` at `priority` (1..=99): the unit's clock and the bridge's answer path then
/// preempt ordinary processes, as the unit's firmware and a lab PC's real-time setup would.
/// Also locks the process's memory (`mlockall`, best effort) so that page reclaim under memory
/// pressure cannot stall the loop. Needs CAP_SYS_NICE (root); returns the error otherwise.
pub fn realtime(priority: i32) -> io::Result<()> {
    // SAFETY: plain flags.
    unsafe {
        libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE);
    }
    let p = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: a valid sched_param for the calling thread.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}
