//! The emulated robot served as AMRISim and MobileSim serve theirs: over TCP (one client at a time,
//! port 8101 by convention), a serial port or a pseudo-terminal, on the real clock.

use super::*;

/// Errors of the robot servers.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The pseudo-terminal could not be created.
    #[error("robot-sim: creating a pseudo-terminal: {0}")]
    Pty(#[source] serialport::Error),
    /// The listening socket could not be set up.
    #[error("robot-sim: {action} {addr}: {source}")]
    Listen {
        /// What failed.
        action: &'static str,
        /// The address.
        addr: SocketAddr,
        /// The error.
        #[source]
        source: std::io::Error,
    },
}

/// Shared control of a running [`RobotServer`].
#[derive(Debug, Default)]
pub struct ServerControl {
    stop: AtomicBool,
    kick: AtomicBool,
    clients: AtomicU64,
}

impl ServerControl {
    /// Asks the server to return (it closes the current client first).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
    }

    /// Whether a stop was asked for.
    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }

    /// Closes the current client's socket mid-run (as a robot reset or a dead link would).
    pub fn kick(&self) {
        self.kick.store(true, Ordering::SeqCst);
    }

    /// Clients accepted so far.
    pub fn clients(&self) -> u64 {
        self.clients.load(Ordering::SeqCst)
    }
}

/// A TCP server for one emulated robot, one client at a time.
#[derive(Debug)]
pub struct RobotServer {
    listener: TcpListener,
    addr: SocketAddr,
    control: Arc<ServerControl>,
}

impl RobotServer {
    /// Binds `listen` (port 0 picks a free port).
    pub fn bind(listen: SocketAddr) -> Result<RobotServer, ServerError> {
        let err = |action, source| ServerError::Listen {
            action,
            addr: listen,
            source,
        };
        let listener = TcpListener::bind(listen).map_err(|e| err("bind", e))?;
        listener
            .set_nonblocking(true)
            .map_err(|e| err("set non-blocking", e))?;
        let addr = listener.local_addr().map_err(|e| err("local address", e))?;
        Ok(RobotServer {
            listener,
            addr,
            control: Arc::new(ServerControl::default()),
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The control handle (stop, kick).
    pub fn control(&self) -> Arc<ServerControl> {
        self.control.clone()
    }

    /// Serves `emu` until [`ServerControl::stop`], on `clock` (use [`Clock::real`]).
    pub fn run<W: Environment>(
        &self,
        emu: &mut Emulator<W>,
        clock: &Clock,
    ) -> Result<(), ServerError> {
        let tick = Duration::from_millis(10);
        let mut out = Vec::with_capacity(1024);
        while !self.control.stopping() {
            match self.listener.accept() {
                Ok((stream, peer)) => {
                    self.control.clients.fetch_add(1, Ordering::SeqCst);
                    tracing::info!(%peer, "robot-sim: client connected");
                    self.control.kick.store(false, Ordering::SeqCst);
                    self.serve_client(stream, emu, clock, &mut out);
                    emu.disconnect();
                    tracing::info!(%peer, "robot-sim: client gone");
                }
                Err(e)
                    if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::Interrupted =>
                {
                    out.clear();
                    emu.handle(clock.now(), &[], &mut out);
                    clock.sleep(tick);
                }
                Err(e) => {
                    tracing::warn!("robot-sim: accept: {e}");
                    clock.sleep(tick);
                }
            }
        }
        Ok(())
    }

    fn serve_client<W: Environment>(
        &self,
        mut stream: TcpStream,
        emu: &mut Emulator<W>,
        clock: &Clock,
        out: &mut Vec<u8>,
    ) {
        if stream.set_nonblocking(false).is_err()
            || stream
                .set_read_timeout(Some(Duration::from_millis(5)))
                .is_err()
            || stream
                .set_write_timeout(Some(Duration::from_secs(1)))
                .is_err()
        {
            return;
        }
        let _ = stream.set_nodelay(true);
        let mut buf = [0u8; 1024];
        loop {
            if self.control.stopping() || self.control.kick.swap(false, Ordering::SeqCst) {
                let _ = stream.shutdown(std::net::Shutdown::Both);
                return;
            }
            let n = match stream.read(&mut buf) {
                Ok(0) => return,
                Ok(n) => n,
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                    ) =>
                {
                    0
                }
                Err(_) => return,
            };
            out.clear();
            emu.handle(clock.now(), buf.get(..n).unwrap_or(&[]), out);
            if !out.is_empty() && stream.write_all(out).is_err() {
                return;
            }
        }
    }
}

/// Serves an emulated P2DX in `world` over TCP at `listen` (the lead's `agvd robot-sim --listen`) on the
/// real clock until `stop` is set. Returns the emulator's counters.
pub fn serve_tcp<W: Environment>(
    listen: SocketAddr,
    params: EmulatorParams,
    world: W,
    stop: Arc<AtomicBool>,
) -> Result<EmulatorStats, ServerError> {
    let server = RobotServer::bind(listen)?;
    tracing::info!(addr = %server.local_addr(), "robot-sim: listening");
    let clock = Clock::real();
    let mut emu = Emulator::new(world, params, clock.now());
    let control = server.control();
    let watcher = {
        let control = control.clone();
        let stop = stop.clone();
        std::thread::spawn(move || {
            while !stop.load(Ordering::SeqCst) && !control.stopping() {
                std::thread::sleep(Duration::from_millis(20));
            }
            control.stop();
        })
    };
    let r = server.run(&mut emu, &clock);
    control.stop();
    let _ = watcher.join();
    r.map(|()| emu.stats())
}

// ---------------------------------------------------------------------------------------------------
// Serial / pseudo-terminal server

/// Serves `emu` on an open serial port (the robot's end of a cable or of a pseudo-terminal) on `clock`
/// until `stop` is set. Like a real robot, it does not notice a client going away: only the watchdog
/// and the next client's CLOSE-and-resync do.
pub fn serve_port<W: Environment>(
    port: &mut dyn serialport::SerialPort,
    emu: &mut Emulator<W>,
    clock: &Clock,
    stop: &AtomicBool,
) {
    let _ = port.set_timeout(Duration::from_millis(5));
    let mut buf = [0u8; 1024];
    let mut out = Vec::with_capacity(1024);
    while !stop.load(Ordering::SeqCst) {
        let n = match port.read(&mut buf) {
            Ok(n) => n,
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::Interrupted => 0,
            Err(_) => {
                // No client end open (a pty master with its slave closed): wait for one.
                clock.sleep(Duration::from_millis(5));
                0
            }
        };
        out.clear();
        emu.handle(clock.now(), buf.get(..n).unwrap_or(&[]), &mut out);
        if !out.is_empty() && port.write_all(&out).is_err() {
            tracing::debug!("robot-sim: write to the serial port failed");
        }
    }
}

/// Serves an emulated P2DX on a new pseudo-terminal on the real clock until `stop` is set: a serial
/// client (agvd with `serial:<path>`, ARIA, the ROS driver) opens the path given to `on_ready`.
pub fn serve_pty<W: Environment>(
    params: EmulatorParams,
    world: W,
    stop: Arc<AtomicBool>,
    on_ready: impl FnOnce(&str),
) -> Result<EmulatorStats, ServerError> {
    let (mut master, slave) = serialport::TTYPort::pair().map_err(ServerError::Pty)?;
    let path = serialport::SerialPort::name(&slave).unwrap_or_default();
    tracing::info!(path, "robot-sim: serving on a pseudo-terminal");
    on_ready(&path);
    let clock = Clock::real();
    let mut emu = Emulator::new(world, params, clock.now());
    // The slave end stays open here so that the master never sees a hang-up between clients.
    serve_port(&mut master, &mut emu, &clock, &stop);
    drop(slave);
    Ok(emu.stats())
}
