//! Byte transports to the robot behind one small trait: a serial port (raw 8N1, configurable baud), TCP
//! (`tcp://host:port` or `host:port`, as MobileSim and AMRISim serve a simulated Pioneer on 8101) and an
//! in-process mock pair for tests.
//!
//! A read waits at most its timeout and returns `Ok(0)` when nothing came: it never blocks forever. A
//! closed connection is [`TransportError::Closed`]; the link then calls [`Transport::reopen`] with backoff.

use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// Errors of a transport.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The peer closed the connection (end of stream, hang-up, or a cut mock).
    #[error("{endpoint}: connection closed")]
    Closed {
        /// The endpoint, as [`Transport::describe`] names it.
        endpoint: String,
    },
    /// An operating-system error.
    #[error("{endpoint}: {action}: {source}")]
    Io {
        /// The endpoint.
        endpoint: String,
        /// What was being done.
        action: &'static str,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// The serial port could not be opened or configured.
    #[error("{endpoint}: {action}: {source}")]
    Serial {
        /// The endpoint.
        endpoint: String,
        /// What was being done.
        action: &'static str,
        /// The error.
        #[source]
        source: serialport::Error,
    },
    /// A TCP address that does not parse or resolve.
    #[error("TCP address {address:?}: {reason}")]
    Address {
        /// The address as given.
        address: String,
        /// Why it is unusable.
        reason: String,
    },
    /// This transport cannot be reopened (a serial port opened without a path, a refusing mock).
    #[error("{endpoint}: cannot reopen: {reason}")]
    Reopen {
        /// The endpoint.
        endpoint: String,
        /// Why.
        reason: &'static str,
    },
}

impl TransportError {
    /// [`TransportError::Closed`] for `endpoint`.
    pub fn closed(endpoint: impl Into<String>) -> Self {
        TransportError::Closed {
            endpoint: endpoint.into(),
        }
    }

    /// [`TransportError::Io`]: `action` on `endpoint` failed with `source`.
    pub fn io(endpoint: &str, action: &'static str, source: std::io::Error) -> Self {
        TransportError::Io {
            endpoint: endpoint.to_string(),
            action,
            source,
        }
    }
}

/// A bidirectional byte stream to the robot.
pub trait Transport: Send {
    /// Reads available bytes into `buf`, waiting at most `timeout` for the first one (`Duration::ZERO`:
    /// do not wait). `Ok(0)`: nothing arrived in time.
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError>;
    /// Writes all of `bytes` (bounded by the transport's write timeout).
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), TransportError>;
    /// Closes the current connection (if any) and opens a new one to the same endpoint.
    fn reopen(&mut self) -> Result<(), TransportError>;
    /// Closes the connection; later reads and writes fail with [`TransportError::Closed`] until
    /// [`Transport::reopen`].
    fn close(&mut self);
    /// The endpoint, for logs: `tcp://host:port`, `serial:/dev/ttyS0@9600`, `mock`.
    fn describe(&self) -> &str;
}

fn timed_out(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
    )
}

fn hung_up(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        ErrorKind::BrokenPipe
            | ErrorKind::ConnectionReset
            | ErrorKind::ConnectionAborted
            | ErrorKind::UnexpectedEof
            | ErrorKind::NotConnected
    )
}

// ---------------------------------------------------------------------------------------------------
// TCP

/// A TCP connection (`tcp://host:port` or `host:port`).
#[derive(Debug)]
pub struct TcpTransport {
    address: String,
    endpoint: String,
    connect_timeout: Duration,
    write_timeout: Duration,
    stream: Option<TcpStream>,
    read_timeout: Option<Duration>,
}

/// Parses `tcp://host:port` or `host:port` into the `host:port` part.
pub fn parse_tcp_address(address: &str) -> Result<&str, TransportError> {
    let hp = address.strip_prefix("tcp://").unwrap_or(address);
    let bad = |reason: &str| TransportError::Address {
        address: address.to_string(),
        reason: reason.to_string(),
    };
    let (host, port) = hp
        .rsplit_once(':')
        .ok_or_else(|| bad("expected host:port"))?;
    if host.is_empty() {
        return Err(bad("empty host"));
    }
    port.parse::<u16>()
        .map_err(|_| bad("the port is not a number in 0..=65535"))?;
    Ok(hp)
}

impl TcpTransport {
    /// Connects to `address` (`tcp://host:port` or `host:port`), waiting at most `connect_timeout` per
    /// resolved address. Writes wait at most `write_timeout`.
    pub fn connect(
        address: &str,
        connect_timeout: Duration,
        write_timeout: Duration,
    ) -> Result<TcpTransport, TransportError> {
        let mut t = TcpTransport::unconnected(address, connect_timeout, write_timeout)?;
        t.reopen()?;
        Ok(t)
    }

    /// A transport for `address` that is not connected yet (only the address is checked): reads and
    /// writes fail with [`TransportError::Closed`] until [`Transport::reopen`], so a [`Link`] over it
    /// keeps trying with backoff until the robot (or simulator) is up.
    ///
    /// [`Link`]: super::link::Link
    pub fn unconnected(
        address: &str,
        connect_timeout: Duration,
        write_timeout: Duration,
    ) -> Result<TcpTransport, TransportError> {
        let hp = parse_tcp_address(address)?.to_string();
        Ok(TcpTransport {
            endpoint: format!("tcp://{hp}"),
            address: hp,
            connect_timeout,
            write_timeout,
            stream: None,
            read_timeout: None,
        })
    }

    /// The peer's address while connected.
    pub fn peer_addr(&self) -> Option<SocketAddr> {
        self.stream.as_ref().and_then(|s| s.peer_addr().ok())
    }

    fn io(&self, action: &'static str, source: std::io::Error) -> TransportError {
        TransportError::io(&self.endpoint, action, source)
    }

    fn closed(&self) -> TransportError {
        TransportError::closed(&self.endpoint)
    }
}

impl Transport for TcpTransport {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        let Some(stream) = self.stream.as_mut() else {
            return Err(self.closed());
        };
        // A zero read timeout means "block" to the OS: use non-blocking mode instead.
        let want = (!timeout.is_zero()).then_some(timeout);
        if self.read_timeout != Some(timeout) {
            let r = match want {
                Some(t) => stream
                    .set_nonblocking(false)
                    .and_then(|_| stream.set_read_timeout(Some(t))),
                None => stream.set_nonblocking(true),
            };
            r.map_err(|e| TransportError::io(&self.endpoint, "set read timeout", e))?;
            self.read_timeout = Some(timeout);
        }
        match stream.read(buf) {
            Ok(0) if !buf.is_empty() => {
                self.stream = None;
                Err(self.closed())
            }
            Ok(n) => Ok(n),
            Err(e) if timed_out(&e) => Ok(0),
            Err(e) if hung_up(&e) => {
                self.stream = None;
                Err(self.closed())
            }
            Err(e) => Err(self.io("read", e)),
        }
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let Some(stream) = self.stream.as_mut() else {
            return Err(self.closed());
        };
        if self.read_timeout == Some(Duration::ZERO) {
            // Non-blocking for reads; writes must block (with their timeout).
            stream
                .set_nonblocking(false)
                .map_err(|e| TransportError::io(&self.endpoint, "set blocking", e))?;
            self.read_timeout = None;
        }
        match stream.write_all(bytes) {
            Ok(()) => Ok(()),
            Err(e) if hung_up(&e) => {
                self.stream = None;
                Err(self.closed())
            }
            Err(e) => Err(self.io("write", e)),
        }
    }

    fn reopen(&mut self) -> Result<(), TransportError> {
        self.close();
        let addrs: Vec<SocketAddr> = self
            .address
            .to_socket_addrs()
            .map_err(|e| TransportError::Address {
                address: self.address.clone(),
                reason: e.to_string(),
            })?
            .collect();
        let mut last = None;
        for a in addrs {
            match TcpStream::connect_timeout(&a, self.connect_timeout) {
                Ok(s) => {
                    s.set_nodelay(true).map_err(|e| self.io("set nodelay", e))?;
                    s.set_write_timeout(Some(self.write_timeout.max(Duration::from_millis(1))))
                        .map_err(|e| self.io("set write timeout", e))?;
                    self.stream = Some(s);
                    self.read_timeout = None;
                    return Ok(());
                }
                Err(e) => last = Some(e),
            }
        }
        Err(match last {
            Some(e) => self.io("connect", e),
            None => TransportError::Address {
                address: self.address.clone(),
                reason: "resolves to no address".to_string(),
            },
        })
    }

    fn close(&mut self) {
        if let Some(s) = self.stream.take() {
            let _ = s.shutdown(std::net::Shutdown::Both);
        }
    }

    fn describe(&self) -> &str {
        &self.endpoint
    }
}

// ---------------------------------------------------------------------------------------------------
// Serial

/// A serial port, raw 8N1 with no flow control.
pub struct SerialTransport {
    path: Option<String>,
    baud: u32,
    endpoint: String,
    write_timeout: Duration,
    port: Option<Box<dyn serialport::SerialPort>>,
}

impl std::fmt::Debug for SerialTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialTransport")
            .field("endpoint", &self.endpoint)
            .field("open", &self.port.is_some())
            .finish()
    }
}

impl SerialTransport {
    /// Opens `path` at `baud`, raw 8N1, no flow control. Writes wait at most `write_timeout`.
    pub fn open(
        path: &str,
        baud: u32,
        write_timeout: Duration,
    ) -> Result<SerialTransport, TransportError> {
        let mut t = SerialTransport::unopened(path, baud, write_timeout);
        t.reopen()?;
        Ok(t)
    }

    /// A transport for `path` that is not open yet: a [`super::link::Link`] over it opens it with
    /// backoff (e.g. a USB adapter not plugged in yet).
    pub fn unopened(path: &str, baud: u32, write_timeout: Duration) -> SerialTransport {
        SerialTransport {
            path: Some(path.to_string()),
            baud,
            endpoint: format!("serial:{path}@{baud}"),
            write_timeout,
            port: None,
        }
    }

    /// Wraps an already-open port (e.g. one end of `serialport::TTYPort::pair()`). It can be reopened
    /// only if the port has a name.
    pub fn from_port(
        port: Box<dyn serialport::SerialPort>,
        write_timeout: Duration,
    ) -> SerialTransport {
        let path = port.name();
        let baud = port.baud_rate().unwrap_or(0);
        SerialTransport {
            endpoint: format!("serial:{}@{baud}", path.as_deref().unwrap_or("<unnamed>")),
            path,
            baud,
            write_timeout,
            port: Some(port),
        }
    }

    fn err(&self, action: &'static str, source: serialport::Error) -> TransportError {
        TransportError::Serial {
            endpoint: self.endpoint.clone(),
            action,
            source,
        }
    }

    fn io(&self, action: &'static str, source: std::io::Error) -> TransportError {
        TransportError::io(&self.endpoint, action, source)
    }

    fn closed(&self) -> TransportError {
        TransportError::closed(&self.endpoint)
    }
}

impl Transport for SerialTransport {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        let Some(port) = self.port.as_mut() else {
            return Err(self.closed());
        };
        if let Err(e) = port.set_timeout(timeout) {
            return Err(self.err("set timeout", e));
        }
        match port.read(buf) {
            Ok(0) if !buf.is_empty() => {
                self.port = None;
                Err(self.closed())
            }
            Ok(n) => Ok(n),
            Err(e) if timed_out(&e) => Ok(0),
            Err(e) if hung_up(&e) || e.kind() == ErrorKind::Other => {
                // POLLHUP (peer gone, USB adapter unplugged) or EIO.
                self.port = None;
                Err(self.closed())
            }
            Err(e) => Err(self.io("read", e)),
        }
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let Some(port) = self.port.as_mut() else {
            return Err(self.closed());
        };
        if let Err(e) = port.set_timeout(self.write_timeout.max(Duration::from_millis(1))) {
            return Err(self.err("set timeout", e));
        }
        match port.write_all(bytes) {
            Ok(()) => Ok(()),
            Err(e) if hung_up(&e) => {
                self.port = None;
                Err(self.closed())
            }
            Err(e) => Err(self.io("write", e)),
        }
    }

    fn reopen(&mut self) -> Result<(), TransportError> {
        self.close();
        let Some(path) = self.path.clone() else {
            return Err(TransportError::Reopen {
                endpoint: self.endpoint.clone(),
                reason: "the port has no path",
            });
        };
        let port = serialport::new(path, self.baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(self.write_timeout)
            .open()
            .map_err(|e| self.err("open", e))?;
        let _ = port.clear(serialport::ClearBuffer::All);
        self.port = Some(port);
        Ok(())
    }

    fn close(&mut self) {
        self.port = None;
    }

    fn describe(&self) -> &str {
        &self.endpoint
    }
}

// ---------------------------------------------------------------------------------------------------
// Mock

#[derive(Debug, Default)]
struct MockState {
    /// Bytes travelling toward end 0 and end 1.
    to: [VecDeque<u8>; 2],
    connected: bool,
    refuse_reopen: bool,
    reopens: u64,
}

#[derive(Debug, Default)]
struct MockShared {
    state: Mutex<MockState>,
    cond: Condvar,
}

impl MockShared {
    fn lock(&self) -> MutexGuard<'_, MockState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// One end of an in-process byte pipe (see [`mock_pair`]). A read with a zero timeout never waits, so
/// tests that drive both ends in one thread run without sleeping.
#[derive(Debug)]
pub struct MockTransport {
    shared: Arc<MockShared>,
    end: usize,
}

/// Test control over a mock pair: cut the connection, refuse reopening.
#[derive(Debug, Clone)]
pub struct MockControl {
    shared: Arc<MockShared>,
}

/// A connected pair of mock transports (write on one, read on the other) and their control.
pub fn mock_pair() -> (MockTransport, MockTransport, MockControl) {
    let shared = Arc::new(MockShared::default());
    shared.lock().connected = true;
    (
        MockTransport {
            shared: shared.clone(),
            end: 0,
        },
        MockTransport {
            shared: shared.clone(),
            end: 1,
        },
        MockControl { shared },
    )
}

impl MockControl {
    /// Cuts the connection abruptly: both ends see [`TransportError::Closed`]; bytes in flight are lost.
    pub fn cut(&self) {
        let mut s = self.shared.lock();
        s.connected = false;
        s.to.iter_mut().for_each(VecDeque::clear);
        self.shared.cond.notify_all();
    }

    /// Whether the pair is connected.
    pub fn is_connected(&self) -> bool {
        self.shared.lock().connected
    }

    /// Makes [`Transport::reopen`] fail (`true`) or succeed (`false`).
    pub fn refuse_reopen(&self, refuse: bool) {
        self.shared.lock().refuse_reopen = refuse;
    }

    /// How many times either end reopened successfully.
    pub fn reopens(&self) -> u64 {
        self.shared.lock().reopens
    }
}

impl Transport for MockTransport {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        let mut s = self.shared.lock();
        if s.connected && s.to[self.end].is_empty() && !timeout.is_zero() {
            s = self
                .shared
                .cond
                .wait_timeout_while(s, timeout, |s| s.connected && s.to[self.end].is_empty())
                .map(|(g, _)| g)
                .unwrap_or_else(|e| e.into_inner().0);
        }
        // Bytes written before a graceful close are still delivered, then the close is seen.
        if !s.connected && s.to[self.end].is_empty() {
            return Err(TransportError::closed("mock"));
        }
        let q = &mut s.to[self.end];
        let n = buf.len().min(q.len());
        for (dst, src) in buf.iter_mut().zip(q.drain(..n)) {
            *dst = src;
        }
        Ok(n)
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let mut s = self.shared.lock();
        if !s.connected {
            return Err(TransportError::closed("mock"));
        }
        s.to[1 - self.end].extend(bytes);
        self.shared.cond.notify_all();
        Ok(())
    }

    fn reopen(&mut self) -> Result<(), TransportError> {
        let mut s = self.shared.lock();
        if s.refuse_reopen {
            return Err(TransportError::Reopen {
                endpoint: "mock".to_string(),
                reason: "refused by the test",
            });
        }
        s.to.iter_mut().for_each(VecDeque::clear);
        s.connected = true;
        s.reopens += 1;
        Ok(())
    }

    fn close(&mut self) {
        // Graceful: what this end wrote is still delivered to the other end; what it had not read is
        // discarded.
        let mut s = self.shared.lock();
        s.connected = false;
        s.to[self.end].clear();
        self.shared.cond.notify_all();
    }

    fn describe(&self) -> &str {
        "mock"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tcp_addresses() {
        assert_eq!(
            parse_tcp_address("tcp://localhost:8101").unwrap(),
            "localhost:8101"
        );
        assert_eq!(
            parse_tcp_address("127.0.0.1:8101").unwrap(),
            "127.0.0.1:8101"
        );
        assert!(parse_tcp_address("tcp://localhost").is_err());
        assert!(parse_tcp_address(":8101").is_err());
        assert!(parse_tcp_address("host:99999").is_err());
    }

    #[test]
    fn mock_pipes_both_ways_cuts_and_reopens() {
        let (mut a, mut b, ctl) = mock_pair();
        let mut buf = [0u8; 8];
        assert_eq!(a.read(&mut buf, Duration::ZERO).unwrap(), 0);
        a.write_all(&[1, 2, 3]).unwrap();
        b.write_all(&[9]).unwrap();
        assert_eq!(b.read(&mut buf, Duration::ZERO).unwrap(), 3);
        assert_eq!(&buf[..3], &[1, 2, 3]);
        assert_eq!(a.read(&mut buf, Duration::from_millis(1)).unwrap(), 1);
        a.write_all(&[4]).unwrap();
        ctl.cut();
        assert!(matches!(
            b.read(&mut buf, Duration::ZERO),
            Err(TransportError::Closed { .. })
        ));
        assert!(a.write_all(&[1]).is_err());
        ctl.refuse_reopen(true);
        assert!(a.reopen().is_err());
        ctl.refuse_reopen(false);
        a.reopen().unwrap();
        // Nothing from before the cut survives.
        assert_eq!(b.read(&mut buf, Duration::ZERO).unwrap(), 0);
        assert_eq!(ctl.reopens(), 1);
    }

    #[test]
    fn tcp_reads_time_out_and_see_the_close() {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let mut t = TcpTransport::connect(
            &format!("tcp://{addr}"),
            Duration::from_secs(1),
            Duration::from_secs(1),
        )
        .unwrap();
        let (mut server, _) = listener.accept().unwrap();
        let mut buf = [0u8; 16];
        assert_eq!(t.read(&mut buf, Duration::ZERO).unwrap(), 0);
        assert_eq!(t.read(&mut buf, Duration::from_millis(5)).unwrap(), 0);
        t.write_all(&[0xFA, 0xFB]).unwrap();
        let mut got = [0u8; 2];
        server.read_exact(&mut got).unwrap();
        assert_eq!(got, [0xFA, 0xFB]);
        server.write_all(&[7, 8]).unwrap();
        let mut n = 0;
        for _ in 0..100 {
            n += t.read(&mut buf[n..], Duration::from_millis(10)).unwrap();
            if n == 2 {
                break;
            }
        }
        assert_eq!(&buf[..n], &[7, 8]);
        drop(server);
        let mut closed = false;
        for _ in 0..100 {
            match t.read(&mut buf, Duration::from_millis(10)) {
                Err(TransportError::Closed { .. }) => {
                    closed = true;
                    break;
                }
                Ok(_) => {}
                Err(e) => panic!("{e}"),
            }
        }
        assert!(closed);
        assert_eq!(t.describe(), format!("tcp://{addr}"));
    }

    #[test]
    fn pty_pair_carries_bytes_and_reports_the_hang_up() {
        let (master, slave) = serialport::TTYPort::pair().unwrap();
        let mut m = SerialTransport::from_port(Box::new(master), Duration::from_millis(100));
        let mut s = SerialTransport::from_port(Box::new(slave), Duration::from_millis(100));
        assert!(s.describe().starts_with("serial:/dev/"));
        let mut buf = [0u8; 16];
        assert_eq!(s.read(&mut buf, Duration::ZERO).unwrap(), 0);
        m.write_all(&[0xFA, 0xFB, 3, 0, 0, 0]).unwrap();
        let mut n = 0;
        for _ in 0..100 {
            n += s.read(&mut buf[n..], Duration::from_millis(10)).unwrap();
            if n == 6 {
                break;
            }
        }
        assert_eq!(&buf[..n], &[0xFA, 0xFB, 3, 0, 0, 0]);
        s.write_all(&[1, 2]).unwrap();
        let mut n = 0;
        for _ in 0..100 {
            n += m.read(&mut buf[n..], Duration::from_millis(10)).unwrap();
            if n == 2 {
                break;
            }
        }
        assert_eq!(&buf[..n], &[1, 2]);
        m.close();
        let mut closed = false;
        for _ in 0..100 {
            match s.read(&mut buf, Duration::from_millis(10)) {
                Err(TransportError::Closed { .. }) => {
                    closed = true;
                    break;
                }
                Ok(_) => {}
                Err(e) => panic!("{e}"),
            }
        }
        assert!(closed, "the slave never saw the master close");
    }
}
