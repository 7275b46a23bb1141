//! The TCP transport (`tcp://host:port` or `host:port`), as MobileSim and AMRISim serve a simulated
//! Pioneer.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::time::Duration;

use super::{Transport, TransportError, hung_up, timed_out};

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
    /// [`Link`]: super::super::link::Link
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
}
