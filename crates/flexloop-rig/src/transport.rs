//! Byte transports for the rig protocol: TCP (with `TCP_NODELAY`) and serial ports, both read
//! with a deadline of microsecond precision (`ppoll`), and the address forms
//! `tcp://HOST:PORT` and `serial:///dev/ttyX?baud=N`.

use std::io::{self, Read, Write};
use std::os::fd::{AsRawFd, RawFd};
use std::time::Duration;

/// A byte stream to the rig.
pub trait Transport: Send {
    /// Sends all of `bytes`.
    fn send(&mut self, bytes: &[u8]) -> io::Result<()>;
    /// Reads what arrives within `timeout` (zero: only what is there); `Ok(0)` when nothing
    /// did. A closed link is an error.
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize>;
}

/// Asks the kernel to wake this thread from its timed waits within 1 µs of the time asked
/// (Linux's default timer slack is 50 µs), as a 1 kHz control loop wants.
pub fn precise_timers() {
    // SAFETY: PR_SET_TIMERSLACK takes the slack in nanoseconds and touches only this thread.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1000 as libc::c_ulong, 0, 0, 0);
    }
}

/// Waits until `deadline`: asleep until its last 200 µs, then spinning (a sleeping thread wakes
/// up to 100 µs late on a virtual machine), as a 1 kHz control loop keeps its schedule.
pub fn sleep_until(deadline: std::time::Instant) {
    let spin = Duration::from_micros(200);
    loop {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        if left.is_zero() {
            return;
        }
        if left > spin {
            std::thread::sleep(left - spin);
        } else {
            std::hint::spin_loop();
        }
    }
}

/// How long a read polls before it sleeps.
const SPIN: Duration = Duration::from_micros(150);

/// Waits until `fd` is readable or `timeout` has passed; true if readable.
fn wait_readable(fd: RawFd, timeout: Duration) -> io::Result<bool> {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: `pfd` and `ts` are valid for the call; one descriptor is passed; no signal mask.
    let n = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
    if n < 0 {
        let e = io::Error::last_os_error();
        if e.kind() == io::ErrorKind::Interrupted {
            return Ok(false);
        }
        return Err(e);
    }
    Ok(n > 0)
}

/// A transport over any readable, writable file descriptor (a TCP stream, a serial port).
pub struct FdTransport<T: Read + Write + AsRawFd + Send> {
    inner: T,
}

impl<T: Read + Write + AsRawFd + Send> FdTransport<T> {
    /// Wraps a stream.
    pub fn new(inner: T) -> Self {
        FdTransport { inner }
    }

    /// The stream.
    pub fn get_ref(&self) -> &T {
        &self.inner
    }
}

impl<T: Read + Write + AsRawFd + Send> Transport for FdTransport<T> {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.inner.write_all(bytes)?;
        self.inner.flush()
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        // Poll without sleeping for the first SPIN of the wait: an answer due within tens of
        // microseconds is then taken without the scheduler's wake-up latency (tens of µs on a
        // virtual machine); a longer wait sleeps in the kernel.
        let fd = self.inner.as_raw_fd();
        let start = std::time::Instant::now();
        let spin = timeout.min(SPIN);
        let mut ready = wait_readable(fd, Duration::ZERO)?;
        while !ready && start.elapsed() < spin {
            std::hint::spin_loop();
            ready = wait_readable(fd, Duration::ZERO)?;
        }
        if !ready {
            ready = wait_readable(fd, timeout.saturating_sub(start.elapsed()))?;
        }
        if !ready {
            return Ok(0);
        }
        match self.inner.read(buf) {
            Ok(0) => Err(io::Error::new(
                io::ErrorKind::ConnectionAborted,
                "the rig closed the link",
            )),
            Ok(n) => Ok(n),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                ) =>
            {
                Ok(0)
            }
            Err(e) => Err(e),
        }
    }
}

/// Where the rig is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RigAddress {
    /// `tcp://HOST:PORT`.
    Tcp(String),
    /// `serial:///dev/ttyX?baud=N`.
    Serial {
        /// Device path.
        path: String,
        /// Baud rate.
        baud: u32,
    },
}

impl std::fmt::Display for RigAddress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RigAddress::Tcp(a) => write!(f, "tcp://{a}"),
            RigAddress::Serial { path, baud } => write!(f, "serial://{path}?baud={baud}"),
        }
    }
}

impl std::str::FromStr for RigAddress {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if let Some(a) = s.strip_prefix("tcp://") {
            if a.rsplit_once(':')
                .is_none_or(|(h, p)| h.is_empty() || p.parse::<u16>().is_err())
            {
                return Err(format!(
                    "`{s}`: write tcp://HOST:PORT, e.g. tcp://127.0.0.1:5800"
                ));
            }
            return Ok(RigAddress::Tcp(a.to_string()));
        }
        if let Some(rest) = s.strip_prefix("serial://") {
            let (path, query) = rest.split_once('?').unwrap_or((rest, ""));
            if !path.starts_with('/') {
                return Err(format!(
                    "`{s}`: write serial:///dev/ttyX?baud=N with an absolute device path"
                ));
            }
            let mut baud = 1_000_000;
            for kv in query.split('&').filter(|k| !k.is_empty()) {
                match kv.split_once('=') {
                    Some(("baud", v)) => {
                        baud = v.parse().map_err(|_| {
                            format!("`{s}`: baud `{v}` is not a number of bits per second")
                        })?
                    }
                    _ => return Err(format!("`{s}`: unknown option `{kv}`; only baud=N")),
                }
            }
            return Ok(RigAddress::Serial {
                path: path.to_string(),
                baud,
            });
        }
        Err(format!(
            "`{s}`: the rig is tcp://HOST:PORT or serial:///dev/ttyX?baud=N"
        ))
    }
}

/// Opens the transport to `address`.
pub fn open(address: &RigAddress) -> io::Result<Box<dyn Transport>> {
    match address {
        RigAddress::Tcp(a) => {
            let s = std::net::TcpStream::connect(a)?;
            // One small frame per period each way: Nagle's algorithm would hold them back.
            s.set_nodelay(true)?;
            Ok(Box::new(FdTransport::new(s)))
        }
        RigAddress::Serial { path, baud } => {
            let port = serialport::new(path, *baud)
                .timeout(Duration::from_millis(100))
                .open_native()
                .map_err(io::Error::other)?;
            Ok(Box::new(FdTransport::new(port)))
        }
    }
}
