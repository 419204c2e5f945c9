//! The links, for the binaries (the only module that does I/O): a serial device in raw mode
//! (the unit's USB CDC port, `/dev/ttyACM*`), a pseudo-terminal standing in for it, and UDP.
//! Raw termios, `openpty`, `epoll` and `eventfd` through `libc`.
//!
//! - [`BridgeLink`]: the bridge's side, driven by the DDS executor through one descriptor
//!   (see its doc); it hands what it reads to the [`BridgeNode`] and writes what the node
//!   queued.
//! - [`UnitLink`]: the virtual unit's side, a pty or a UDP socket, for the `pendulum-vunit`
//!   loop and its [`Vunit`].

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::path::{Path, PathBuf};
use std::time::Duration;

use pendulum_runtime::{AnyNode, Context};

use crate::node::{BridgeNode, LinkKind};
use crate::protocol::{self, Frame};
use crate::vunit::{Framing, Vunit};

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
    // Non-blocking: a device whose buffer is full drops a frame instead of stalling the
    // caller (the bridge's one loop thread).
    let fd = unsafe {
        libc::open(
            c.as_ptr(),
            libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC | libc::O_NONBLOCK,
        )
    };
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

/// Where the bridge's unit is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkSpec {
    /// A serial device (or a pty's host end), reopened whenever it vanished.
    Serial(PathBuf),
    /// A UDP address, from a local address.
    Udp {
        /// The unit's address.
        unit: String,
        /// Local address to bind.
        bind: String,
    },
}

impl LinkSpec {
    /// The node's view of the link: its kind and name.
    pub fn kind_and_name(&self) -> (LinkKind, String) {
        match self {
            LinkSpec::Serial(p) => (LinkKind::Stream, p.display().to_string()),
            LinkSpec::Udp { unit, .. } => (LinkKind::Datagram, unit.clone()),
        }
    }
}

enum LinkIo {
    Serial { path: PathBuf, fd: Option<OwnedFd> },
    Udp(UdpSocket),
}

/// Called with the node when the link's descriptor is readable (the DDS executor's
/// `FdHandler`).
pub type ReadableHook = Box<dyn FnMut(&mut dyn AnyNode, &mut Context<'_>)>;

/// Called with the node after each of its handlers (the DDS executor's `AfterHandler`).
pub type AfterHook = Box<dyn FnMut(&mut dyn AnyNode)>;

/// `epoll_event.u64` of the wake-up eventfd and of the device.
const WAKE: u64 = 0;
const DEVICE: u64 = 1;
/// Rounds of the inner epoll per call (each drains what was ready).
const SERVICE_ROUNDS: usize = 64;

/// The bridge's link as the executor sees it: one descriptor, an epoll instance of its own
/// (level-triggered) holding the device or socket and an eventfd. The executor registers
/// that descriptor once, so a serial device that vanishes and comes back under a new
/// descriptor needs no new registration; the eventfd wakes the handler when the node asks
/// for the link to be opened (the request comes from a timer, the open is done here, and
/// its outcome goes back to the node with the handler's [`Context`]).
pub struct BridgeLink {
    epoll: OwnedFd,
    wake: OwnedFd,
    io: LinkIo,
    buf: Vec<u8>,
    raw: Vec<u8>,
    out: Vec<u8>,
}

fn cvt(r: libc::c_int) -> io::Result<libc::c_int> {
    if r < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(r)
    }
}

fn epoll_add(epoll: RawFd, fd: RawFd, token: u64) -> io::Result<()> {
    let mut ev = libc::epoll_event {
        events: libc::EPOLLIN as u32,
        u64: token,
    };
    // SAFETY: valid descriptors and an event to copy.
    cvt(unsafe { libc::epoll_ctl(epoll, libc::EPOLL_CTL_ADD, fd, &mut ev) }).map(|_| ())
}

impl BridgeLink {
    /// The link of `spec`: a UDP socket is bound and connected now (errors are the caller's
    /// to report); a serial device is opened when the node asks.
    pub fn new(spec: &LinkSpec) -> io::Result<Self> {
        // SAFETY: plain flags; the results are fresh descriptors owned below.
        let epoll = unsafe { OwnedFd::from_raw_fd(cvt(libc::epoll_create1(libc::EPOLL_CLOEXEC))?) };
        // SAFETY: as above.
        let wake = unsafe {
            OwnedFd::from_raw_fd(cvt(libc::eventfd(
                0,
                libc::EFD_NONBLOCK | libc::EFD_CLOEXEC,
            ))?)
        };
        epoll_add(epoll.as_raw_fd(), wake.as_raw_fd(), WAKE)?;
        let io = match spec {
            LinkSpec::Serial(p) => LinkIo::Serial {
                path: p.clone(),
                fd: None,
            },
            LinkSpec::Udp { unit, bind } => {
                let sock = UdpSocket::bind(bind)
                    .map_err(|e| io::Error::new(e.kind(), format!("bind {bind}: {e}")))?;
                sock.connect(unit)
                    .map_err(|e| io::Error::new(e.kind(), format!("UDP connect {unit}: {e}")))?;
                sock.set_nonblocking(true)?;
                epoll_add(epoll.as_raw_fd(), sock.as_raw_fd(), DEVICE)?;
                LinkIo::Udp(sock)
            }
        };
        Ok(BridgeLink {
            epoll,
            wake,
            io,
            buf: vec![0; 4096],
            raw: Vec::with_capacity(protocol::MAX_FRAME_LEN),
            out: Vec::with_capacity(protocol::MAX_BLOCK_LEN),
        })
    }

    /// The descriptor the executor waits on.
    pub fn fd(&self) -> RawFd {
        self.epoll.as_raw_fd()
    }

    /// The executor's hooks for the [`BridgeNode`]: the descriptor, its readable handler
    /// ([`service`](Self::service)) and the after-each hook ([`flush`](Self::flush)).
    pub fn into_hooks(self) -> (RawFd, ReadableHook, AfterHook) {
        let fd = self.fd();
        let link = std::rc::Rc::new(std::cell::RefCell::new(self));
        let l = link.clone();
        let on_readable = Box::new(move |n: &mut dyn AnyNode, ctx: &mut Context<'_>| {
            if let Some(b) = n.as_any_mut().downcast_mut::<BridgeNode>() {
                l.borrow_mut().service(b, ctx);
            }
        });
        let after_each = Box::new(move |n: &mut dyn AnyNode| {
            if let Some(b) = n.as_any_mut().downcast_mut::<BridgeNode>() {
                link.borrow_mut().flush(b);
            }
        });
        (fd, on_readable, after_each)
    }

    /// The readable handler: reads what the device or socket has (the node decodes it), and
    /// opens the link when the node asked.
    pub fn service(&mut self, node: &mut BridgeNode, ctx: &mut Context<'_>) {
        let mut evs = [libc::epoll_event { events: 0, u64: 0 }; 4];
        for _ in 0..SERVICE_ROUNDS {
            // SAFETY: a valid epoll descriptor and room for evs.len() events; no wait.
            let n = unsafe {
                libc::epoll_wait(
                    self.epoll.as_raw_fd(),
                    evs.as_mut_ptr(),
                    evs.len() as i32,
                    0,
                )
            };
            if n <= 0 {
                break;
            }
            for ev in &evs[..n as usize] {
                let (token, events) = (ev.u64, ev.events);
                match token {
                    WAKE => {
                        let mut b = [0u8; 8];
                        // SAFETY: reading the eventfd's 8-byte counter into b.
                        unsafe { libc::read(self.wake.as_raw_fd(), b.as_mut_ptr().cast(), 8) };
                    }
                    _ => self.read_device(events, node, ctx),
                }
            }
        }
        if node.take_open_request() {
            self.open(node, ctx);
        }
    }

    fn open(&mut self, node: &mut BridgeNode, ctx: &mut Context<'_>) {
        let LinkIo::Serial { path, fd } = &mut self.io else {
            node.link_up(ctx);
            return;
        };
        *fd = None;
        match open_serial(path).and_then(|f| {
            epoll_add(self.epoll.as_raw_fd(), f.as_raw_fd(), DEVICE)?;
            Ok(f)
        }) {
            Ok(f) => {
                *fd = Some(f);
                node.link_up(ctx);
            }
            Err(e) => node.link_open_failed(&e.to_string(), ctx),
        }
    }

    fn read_device(&mut self, events: u32, node: &mut BridgeNode, ctx: &mut Context<'_>) {
        let hung_up = events & (libc::EPOLLHUP | libc::EPOLLERR) as u32 != 0;
        match &mut self.io {
            LinkIo::Serial { fd, .. } => {
                let Some(f) = fd.as_ref() else { return };
                let raw = f.as_raw_fd();
                let why = loop {
                    match read_fd(raw, &mut self.buf) {
                        Ok(0) if hung_up => break Some("the device hung up".to_string()),
                        Ok(0) => break None,
                        Ok(n) => node.on_bytes(&self.buf[..n], ctx),
                        Err(e) if e.kind() == io::ErrorKind::WouldBlock => break None,
                        Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                        Err(e) => break Some(format!("read: {e}")),
                    }
                };
                if let Some(why) = why {
                    // Closing the descriptor takes it out of the epoll set.
                    *fd = None;
                    node.link_down(&why, ctx);
                }
            }
            LinkIo::Udp(sock) => loop {
                match sock.recv(&mut self.buf) {
                    Ok(n) => node.on_datagram(&self.buf[..n], ctx),
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                    Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {
                        node.link_down(&format!("unit unreachable: {e}"), ctx);
                        break;
                    }
                    Err(e) => {
                        node.link_down(&format!("recv: {e}"), ctx);
                        break;
                    }
                }
            },
        }
    }

    /// The after-each hook: writes the frames the node queued (a COBS block each on a byte
    /// stream, a datagram each on UDP) and wakes [`service`](Self::service) when the node
    /// asks for the link to be opened.
    pub fn flush(&mut self, node: &mut BridgeNode) {
        if node.open_requested() {
            let one = 1u64.to_ne_bytes();
            // SAFETY: writing 8 bytes to our eventfd.
            unsafe { libc::write(self.wake.as_raw_fd(), one.as_ptr().cast(), 8) };
        }
        let mut failed = 0;
        for f in node.outgoing() {
            if !self.write(&f) {
                failed += 1;
            }
        }
        for _ in 0..failed {
            node.on_write_error();
        }
    }

    fn write(&mut self, f: &Frame) -> bool {
        self.out.clear();
        match &self.io {
            LinkIo::Serial { fd: Some(fd), .. } => {
                self.raw.clear();
                protocol::encode_frame_into(f, &mut self.raw);
                crate::cobs::encode_into(&self.raw, &mut self.out);
                self.out.push(0);
                write_all_fd(fd.as_raw_fd(), &self.out).unwrap_or(false)
            }
            LinkIo::Serial { fd: None, .. } => false,
            LinkIo::Udp(sock) => {
                protocol::encode_frame_into(f, &mut self.out);
                sock.send(&self.out).is_ok()
            }
        }
    }
}

/// Where the virtual unit speaks.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum UnitLinkSpec {
    /// A new pty, optionally symlinked to a stable name.
    Pty(Option<PathBuf>),
    /// UDP on this local address.
    Udp(String),
}

enum UnitIo {
    Pty(Pty, Option<PathBuf>),
    Udp {
        sock: UdpSocket,
        host: Option<SocketAddr>,
    },
}

/// The virtual unit's link: a pty (the USB CDC stand-in) or a UDP socket whose host is the
/// sender of the last HELLO.
pub struct UnitLink {
    io: UnitIo,
}

impl UnitLink {
    /// Opens the pty (and its symlink) or binds the socket.
    pub fn open(spec: &UnitLinkSpec) -> io::Result<Self> {
        let io = match spec {
            UnitLinkSpec::Udp(a) => {
                let sock = UdpSocket::bind(a)
                    .map_err(|e| io::Error::new(e.kind(), format!("bind UDP {a}: {e}")))?;
                sock.set_nonblocking(true)?;
                UnitIo::Udp { sock, host: None }
            }
            UnitLinkSpec::Pty(link) => {
                let p = Pty::open()?;
                if let Some(l) = link {
                    let _ = std::fs::remove_file(l);
                    std::os::unix::fs::symlink(&p.path, l).map_err(|e| {
                        io::Error::new(
                            e.kind(),
                            format!("symlink {} -> {}: {e}", l.display(), p.path),
                        )
                    })?;
                }
                UnitIo::Pty(p, link.clone())
            }
        };
        Ok(UnitLink { io })
    }

    /// `pty /dev/pts/N (linked as L)` or `udp ADDR:PORT`.
    pub fn describe(&self) -> String {
        match &self.io {
            UnitIo::Pty(p, l) => format!(
                "pty {}{}",
                p.path,
                l.as_ref()
                    .map(|l| format!(" (linked as {})", l.display()))
                    .unwrap_or_default()
            ),
            UnitIo::Udp { sock, .. } => match sock.local_addr() {
                Ok(a) => format!("udp {a}"),
                Err(_) => "udp".to_string(),
            },
        }
    }

    /// How frames go on this link.
    pub fn framing(&self) -> Framing {
        match self.io {
            UnitIo::Pty(..) => Framing::Stream,
            UnitIo::Udp { .. } => Framing::Datagram,
        }
    }

    /// The descriptor to wait on.
    pub fn fd(&self) -> RawFd {
        match &self.io {
            UnitIo::Pty(p, _) => p.master.as_raw_fd(),
            UnitIo::Udp { sock, .. } => sock.as_raw_fd(),
        }
    }

    /// Reads what arrived and hands it to `unit` at `now_ns` (the pty: one read; UDP: every
    /// datagram waiting).
    pub fn receive(&mut self, unit: &mut Vunit, now_ns: i64, buf: &mut [u8]) -> io::Result<()> {
        match &mut self.io {
            UnitIo::Pty(p, _) => match read_fd(p.master.as_raw_fd(), buf) {
                Ok(k) => unit.on_bytes(&mut buf[..k], now_ns),
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                Err(e) => return Err(e),
            },
            UnitIo::Udp { sock, host } => {
                // Every datagram waiting: recv_from fails with WouldBlock when none is left
                // (and with the error of an ICMP reply to a send, which ends this read).
                while let Ok((k, from)) = sock.recv_from(buf) {
                    if unit.on_datagram(&mut buf[..k], now_ns) {
                        *host = Some(from);
                    }
                }
            }
        }
        Ok(())
    }

    /// Sends one frame's bytes; whether the link took them (a pty whose buffer is full, or a
    /// UDP unit that has no host yet, drops them).
    pub fn send(&mut self, bytes: &[u8]) -> bool {
        match &mut self.io {
            UnitIo::Pty(p, _) => write_all_fd(p.master.as_raw_fd(), bytes).unwrap_or(false),
            UnitIo::Udp { sock, host } => match host {
                Some(h) => sock.send_to(bytes, *h).is_ok(),
                None => false,
            },
        }
    }
}

impl Drop for UnitLink {
    /// Removes the pty's symlink.
    fn drop(&mut self) {
        if let UnitIo::Pty(_, Some(l)) = &self.io {
            let _ = std::fs::remove_file(l);
        }
    }
}
