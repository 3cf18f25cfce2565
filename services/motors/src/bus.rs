//! The transport under the driver: one trait, two protocol implementations. Protocol 2.0 goes
//! through the `dynamixel2` crate; Protocol 1.0 (NICO's stock MX firmware, which `dynamixel2`
//! does not speak) through our packet layer over `serial2`.

use std::path::Path;
use std::time::{Duration, Instant};

use mimic_nico::Protocol;
use serial2::SerialPort;

use crate::protocol::{instruction as inst, v1, v2, PacketError, Scan, StatusPacket, BROADCAST_ID};

/// The serial ports on this machine (serial2's list, e.g. /dev/ttyACM0, /dev/ttyUSB0), for an
/// error that names what does exist when the configured port does not.
pub fn serial_ports() -> Vec<String> {
    SerialPort::available_ports()
        .map(|ports| ports.iter().map(|p| p.display().to_string()).collect())
        .unwrap_or_default()
}

/// A failed exchange with one servo (or with the port).
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("servo {id}: no reply (timeout)")]
    Timeout { id: u8 },
    #[error("servo {id}: reply failed its checksum")]
    Checksum { id: u8 },
    #[error("servo {id}: malformed reply: {reason}")]
    Malformed { id: u8, reason: String },
    #[error("servo {id} refused the instruction: status error {error:#04x}")]
    Status { id: u8, error: u8 },
    #[error("serial port I/O: {0}")]
    Io(#[from] std::io::Error),
}

impl BusError {
    /// The [`mimic_common::fault`] bit this error sets in the robot state.
    pub fn fault_bit(&self) -> u8 {
        use mimic_common::fault;
        match self {
            BusError::Timeout { .. } => fault::TIMEOUT,
            BusError::Checksum { .. } => fault::CHECKSUM,
            _ => fault::OTHER,
        }
    }
}

/// A servo's answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    pub id: u8,
    pub data: Vec<u8>,
    /// The servo flags a hardware problem (2.0: alert bit; 1.0: any hardware error bit).
    pub alert: bool,
    /// Protocol 1.0 carries the hardware error bits in every status packet (2.0 layout);
    /// Protocol 2.0 needs a read of the Hardware Error Status register instead.
    pub hardware_error: Option<u8>,
}

/// What the driver needs from a bus.
pub trait ServoBus: Send {
    fn protocol(&self) -> Protocol;
    /// Pings `id` and returns its model number.
    fn ping(&mut self, id: u8) -> Result<u16, BusError>;
    fn read(&mut self, id: u8, addr: u16, len: u16) -> Result<Reply, BusError>;
    fn write(&mut self, id: u8, addr: u16, data: &[u8]) -> Result<Reply, BusError>;
    /// One broadcast packet writing `len` bytes at `addr` of each listed servo; no replies.
    fn sync_write(&mut self, addr: u16, len: u16, items: &[(u8, Vec<u8>)]) -> Result<(), BusError>;
    /// Reads `len` bytes at `addr` from each id (one Sync Read on 2.0, one Read each on 1.0).
    /// The outer error is a port failure; inner ones are per servo.
    fn sync_read(&mut self, ids: &[u8], addr: u16, len: u16) -> Result<Vec<Result<Reply, BusError>>, BusError>;
}

/// Opens a bus of the given protocol on `port`.
/// Opens a bus of the given protocol on `port`, with the SDK's 34 ms reply timeout.
pub fn open_bus(port: &Path, baud: u32, protocol: Protocol) -> std::io::Result<Box<dyn ServoBus>> {
    open_bus_with_timeout(port, baud, protocol, Duration::from_millis(34))
}

/// Like [`open_bus`] with another reply timeout (every instruction that gets a reply; a loaded
/// host, e.g. the emulator's thread on a busy test machine, may need more than 34 ms).
pub fn open_bus_with_timeout(
    port: &Path,
    baud: u32,
    protocol: Protocol,
    reply_timeout: Duration,
) -> std::io::Result<Box<dyn ServoBus>> {
    Ok(match protocol {
        Protocol::V1 => {
            let mut b = V1Bus::open(port, baud)?;
            b.reply_timeout = reply_timeout;
            Box::new(b)
        }
        Protocol::V2 => {
            let mut b = V2Bus::open(port, baud)?;
            b.reply_timeout = reply_timeout;
            Box::new(b)
        }
    })
}

// ---------------------------------------------------------------- Protocol 2.0 (dynamixel2)

/// Protocol 2.0 through `dynamixel2`: the bus, sync write and the encoding of every instruction.
/// Replies are parsed by our strict packet layer instead: `dynamixel2` 0.9.1 fails to remove
/// byte stuffing when three or more 0xFF precede the stuffed 0xFD (its matcher restarts at the
/// wrong state), which happens on real servos whenever e.g. a velocity of -1 (FF FF FF FF)
/// precedes a byte 0xFD; and its ping and write wait a fixed 34 ms, not `reply_timeout`.
pub struct V2Bus {
    bus: dynamixel2::Bus<Vec<u8>, Vec<u8>>,
    /// A second handle on the same port, for reading replies ourselves.
    reader: SerialPort,
    baud: u32,
    rx: Vec<u8>,
    /// Added to the reply's wire time.
    pub reply_timeout: Duration,
}

impl V2Bus {
    pub fn open(port: &Path, baud: u32) -> std::io::Result<Self> {
        let serial = SerialPort::open(port, baud)?;
        let reader = serial.try_clone()?;
        // Larger buffers than the crate's 128 bytes: a sync read's replies arrive back to back.
        let bus = dynamixel2::Bus::with_buffers(serial, vec![0; 1024], vec![0; 1024])
            .map_err(|e| std::io::Error::other(format!("configuring the bus: {e:?}")))?;
        Ok(Self { bus, reader, baud, rx: Vec::with_capacity(1024), reply_timeout: Duration::from_millis(34) })
    }

    /// Sends a Read / Sync Read instruction through `dynamixel2` (which also discards stale input).
    fn send(&mut self, id: u8, instruction: u8, params: &[u8]) -> Result<(), BusError> {
        self.bus
            .write_instruction(id, instruction, params.len(), |buf| buf.copy_from_slice(params))
            .map_err(map_write_error)?;
        self.rx.clear();
        Ok(())
    }

    /// Sends an instruction encoded by our packet layer (for parameters that need stuffing).
    fn send_raw(&mut self, id: u8, instruction: u8, params: &[u8]) -> Result<(), BusError> {
        self.reader.discard_input_buffer()?;
        self.rx.clear();
        self.reader.write_all(&v2::encode_instruction(id, instruction, params))?;
        Ok(())
    }

    /// Reply timeout: the reply's time on the wire plus the 34 ms ROBOTIS' SDK allows.
    fn timeout(&self, reply_params: usize) -> Duration {
        let bits = (11 + reply_params) as f64 * 10.0;
        Duration::from_secs_f64(bits / self.baud as f64) + self.reply_timeout
    }

    /// The next status packet; `Ok(None)` on timeout; `Err(Checksum)` for a damaged packet.
    fn receive(&mut self, reply_params: usize, id_hint: u8) -> Result<Option<StatusPacket>, BusError> {
        let deadline = Instant::now() + self.timeout(reply_params);
        self.receive_until(deadline, id_hint)
    }

    fn receive_until(&mut self, deadline: Instant, id_hint: u8) -> Result<Option<StatusPacket>, BusError> {
        let mut buf = [0u8; 512];
        loop {
            match v2::scan_status(&self.rx) {
                Scan::Packet { packet, consumed } => {
                    self.rx.drain(..consumed);
                    return Ok(Some(packet));
                }
                Scan::Garbage { consumed, reason } => {
                    self.rx.drain(..consumed);
                    if matches!(reason, PacketError::Checksum { .. }) {
                        return Err(BusError::Checksum { id: id_hint });
                    }
                    continue;
                }
                Scan::Incomplete => {}
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            self.reader.set_read_timeout(deadline - now)?;
            match self.reader.read(&mut buf) {
                Ok(n) => self.rx.extend_from_slice(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => return Ok(None),
                Err(e) => return Err(BusError::Io(e)),
            }
        }
    }

    /// The status packet of `id` with `len` parameters, waiting at most [`Self::timeout`];
    /// replies from other ids are skipped.
    fn reply(&mut self, id: u8, len: u16) -> Result<Reply, BusError> {
        loop {
            match self.receive(len as usize, id)? {
                None => return Err(BusError::Timeout { id }),
                Some(p) if p.id != id => tracing::debug!(id = p.id, expected = id, "reply from another id ignored"),
                Some(p) => return reply_from_v2(id, p, len),
            }
        }
    }
}

/// A servo's answer to a ping: who it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PingReply {
    pub id: u8,
    pub model_number: u16,
    pub firmware: u8,
}

impl V2Bus {
    /// Protocol 2.0's broadcast ping: every servo at this rate answers, one after another, with
    /// its model number and firmware; answers are collected for `window` (ROBOTIS' SDK waits
    /// 3 ms per possible id). A damaged answer is skipped (it cannot say whose it is).
    pub fn broadcast_ping(&mut self, window: Duration) -> Result<Vec<PingReply>, BusError> {
        self.send(BROADCAST_ID, inst::PING, &[])?;
        let deadline = Instant::now() + window;
        let mut found: Vec<PingReply> = Vec::new();
        loop {
            match self.receive_until(deadline, BROADCAST_ID) {
                Ok(None) => break,
                Ok(Some(p)) if p.params.len() == 3 => {
                    if !found.iter().any(|f| f.id == p.id) {
                        let model_number = u16::from_le_bytes([p.params[0], p.params[1]]);
                        found.push(PingReply { id: p.id, model_number, firmware: p.params[2] });
                    }
                }
                Ok(Some(p)) => tracing::debug!(id = p.id, len = p.params.len(), "broadcast ping: not a ping reply"),
                Err(BusError::Checksum { .. }) => tracing::debug!("broadcast ping: a damaged answer skipped"),
                Err(e) => return Err(e),
            }
        }
        found.sort_by_key(|f| f.id);
        Ok(found)
    }
}

/// True when `params` contain `FF FF FD` (Protocol 2.0 must stuff them).
fn needs_stuffing(params: &[u8]) -> bool {
    params.windows(3).any(|w| w == [0xFF, 0xFF, 0xFD])
}

fn reply_from_v2(id: u8, p: StatusPacket, len: u16) -> Result<Reply, BusError> {
    if p.error & !v2::error_code::ALERT_BIT != 0 {
        return Err(BusError::Status { id, error: p.error });
    }
    if p.params.len() != len as usize {
        return Err(BusError::Malformed { id, reason: format!("{} bytes instead of {len}", p.params.len()) });
    }
    Ok(Reply { id, data: p.params, alert: p.error & v2::error_code::ALERT_BIT != 0, hardware_error: None })
}

fn map_write_error(e: dynamixel2::WriteError) -> BusError {
    match e {
        dynamixel2::WriteError::Write(e) | dynamixel2::WriteError::DiscardBuffer(e) => BusError::Io(e),
        dynamixel2::WriteError::BufferTooSmall(b) => {
            BusError::Io(std::io::Error::other(format!("instruction larger than the write buffer: {b:?}")))
        }
    }
}

impl ServoBus for V2Bus {
    fn protocol(&self) -> Protocol {
        Protocol::V2
    }

    fn ping(&mut self, id: u8) -> Result<u16, BusError> {
        self.send(id, inst::PING, &[])?;
        // Model number (little endian) and firmware version.
        let r = self.reply(id, 3)?;
        Ok(u16::from_le_bytes([r.data[0], r.data[1]]))
    }

    fn read(&mut self, id: u8, addr: u16, len: u16) -> Result<Reply, BusError> {
        let mut params = addr.to_le_bytes().to_vec();
        params.extend_from_slice(&len.to_le_bytes());
        self.send(id, inst::READ, &params)?;
        self.reply(id, len)
    }

    fn write(&mut self, id: u8, addr: u16, data: &[u8]) -> Result<Reply, BusError> {
        let mut params = addr.to_le_bytes().to_vec();
        params.extend_from_slice(data);
        if needs_stuffing(&params) {
            // dynamixel2 0.9.1 would send these parameters unstuffed (see the type's docs).
            self.send_raw(id, inst::WRITE, &params)?;
        } else {
            self.send(id, inst::WRITE, &params)?;
        }
        if id == BROADCAST_ID {
            return Ok(Reply { id, data: Vec::new(), alert: false, hardware_error: None });
        }
        self.reply(id, 0)
    }

    fn sync_write(&mut self, addr: u16, len: u16, items: &[(u8, Vec<u8>)]) -> Result<(), BusError> {
        if let Some((id, d)) = items.iter().find(|(_, d)| d.len() != len as usize) {
            return Err(BusError::Malformed {
                id: *id,
                reason: format!("sync write data of {} bytes, expected {len}", d.len()),
            });
        }
        let mut params = addr.to_le_bytes().to_vec();
        params.extend_from_slice(&len.to_le_bytes());
        for (id, d) in items {
            params.push(*id);
            params.extend_from_slice(d);
        }
        if needs_stuffing(&params) {
            return self.send_raw(BROADCAST_ID, inst::SYNC_WRITE, &params);
        }
        let data: Vec<dynamixel2::instructions::SyncWriteData<&[u8]>> = items
            .iter()
            .map(|(id, d)| dynamixel2::instructions::SyncWriteData { motor_id: *id, data: d.as_slice() })
            .collect();
        self.bus.sync_write(addr, len, &data).map_err(map_write_error)
    }

    fn sync_read(&mut self, ids: &[u8], addr: u16, len: u16) -> Result<Vec<Result<Reply, BusError>>, BusError> {
        // Replies come in id-list order; attribute each by its packet id and mark skipped ids
        // as timed out, so one silent servo does not make the next one look wrong.
        let mut params = addr.to_le_bytes().to_vec();
        params.extend_from_slice(&len.to_le_bytes());
        params.extend_from_slice(ids);
        self.send(BROADCAST_ID, inst::SYNC_READ, &params)?;
        let mut out: Vec<Option<Result<Reply, BusError>>> = (0..ids.len()).map(|_| None).collect();
        let mut next = 0; // first id in the list that may still answer
        while next < ids.len() {
            match self.receive(len as usize, ids[next]) {
                Ok(None) => break,
                Ok(Some(p)) => {
                    let Some(k) = ids[next..].iter().position(|x| *x == p.id).map(|k| k + next) else {
                        tracing::debug!(id = p.id, "sync read: reply from an id not (or no longer) expected");
                        continue;
                    };
                    out[k] = Some(reply_from_v2(p.id, p, len));
                    next = k + 1;
                }
                // A damaged reply does not say reliably whose it is: it belongs to the first id
                // that has not answered yet.
                Err(e @ BusError::Checksum { .. }) => {
                    out[next] = Some(Err(e));
                    next += 1;
                }
                Err(e) => return Err(e),
            }
        }
        Ok(out.into_iter().zip(ids).map(|(r, &id)| r.unwrap_or(Err(BusError::Timeout { id }))).collect())
    }
}

// ---------------------------------------------------------------- Protocol 1.0 (our packets)

pub struct V1Bus {
    port: SerialPort,
    baud: u32,
    rx: Vec<u8>,
    /// Added to the reply's wire time.
    pub reply_timeout: Duration,
}

impl V1Bus {
    pub fn open(path: &Path, baud: u32) -> std::io::Result<Self> {
        let port = SerialPort::open(path, baud)?;
        Ok(Self { port, baud, rx: Vec::with_capacity(256), reply_timeout: Duration::from_millis(34) })
    }

    /// Reply timeout: the reply's time on the wire plus the 34 ms ROBOTIS' SDK allows.
    fn timeout(&self, reply_params: usize) -> Duration {
        let bits = (6 + reply_params) as f64 * 10.0;
        Duration::from_secs_f64(bits / self.baud as f64) + self.reply_timeout
    }

    fn send(&mut self, id: u8, instruction: u8, params: &[u8]) -> Result<(), BusError> {
        if params.len() > 253 {
            return Err(BusError::Malformed { id, reason: format!("{} parameters exceed a 1.0 packet", params.len()) });
        }
        self.port.discard_input_buffer()?;
        self.rx.clear();
        self.port.write_all(&v1::encode_instruction(id, instruction, params))?;
        Ok(())
    }

    fn receive(&mut self, id: u8, reply_params: usize) -> Result<Reply, BusError> {
        let deadline = Instant::now() + self.timeout(reply_params);
        let mut buf = [0u8; 256];
        loop {
            match v1::scan_status(&self.rx) {
                Scan::Packet { packet, consumed } => {
                    self.rx.drain(..consumed);
                    return reply_from(id, packet);
                }
                Scan::Garbage { consumed, reason } => {
                    self.rx.drain(..consumed);
                    if matches!(reason, PacketError::Checksum { .. }) {
                        return Err(BusError::Checksum { id });
                    }
                    continue;
                }
                Scan::Incomplete => {}
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(BusError::Timeout { id });
            }
            self.port.set_read_timeout(deadline - now)?;
            match self.port.read(&mut buf) {
                Ok(n) => self.rx.extend_from_slice(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => return Err(BusError::Timeout { id }),
                Err(e) => return Err(BusError::Io(e)),
            }
        }
    }

    fn transact(&mut self, id: u8, instruction: u8, params: &[u8], reply_params: usize) -> Result<Reply, BusError> {
        self.send(id, instruction, params)?;
        self.receive(id, reply_params)
    }
}

fn reply_from(id: u8, p: StatusPacket) -> Result<Reply, BusError> {
    if p.id != id {
        return Err(BusError::Malformed { id, reason: format!("reply came from id {}", p.id) });
    }
    let hardware = p.error & v1::error_bit::HARDWARE_MASK;
    if p.error & !v1::error_bit::HARDWARE_MASK != 0 {
        return Err(BusError::Status { id, error: p.error });
    }
    Ok(Reply { id, data: p.params, alert: hardware != 0, hardware_error: Some(hardware) })
}

impl ServoBus for V1Bus {
    fn protocol(&self) -> Protocol {
        Protocol::V1
    }

    fn ping(&mut self, id: u8) -> Result<u16, BusError> {
        let r = self.transact(id, inst::PING, &[], 0)?;
        if !r.data.is_empty() {
            return Err(BusError::Malformed { id, reason: "ping reply carries parameters".into() });
        }
        // A 1.0 ping does not carry the model number: read it.
        let model = self.read(id, 0, 2)?;
        Ok(u16::from_le_bytes([model.data[0], model.data[1]]))
    }

    fn read(&mut self, id: u8, addr: u16, len: u16) -> Result<Reply, BusError> {
        let (Ok(a), Ok(l)) = (u8::try_from(addr), u8::try_from(len)) else {
            return Err(BusError::Malformed {
                id,
                reason: format!("address {addr}/length {len} beyond a 1.0 control table"),
            });
        };
        let r = self.transact(id, inst::READ, &[a, l], len as usize)?;
        if r.data.len() != len as usize {
            return Err(BusError::Malformed { id, reason: format!("{} bytes instead of {len}", r.data.len()) });
        }
        Ok(r)
    }

    fn write(&mut self, id: u8, addr: u16, data: &[u8]) -> Result<Reply, BusError> {
        let Ok(a) = u8::try_from(addr) else {
            return Err(BusError::Malformed { id, reason: format!("address {addr} beyond a 1.0 control table") });
        };
        let mut params = Vec::with_capacity(1 + data.len());
        params.push(a);
        params.extend_from_slice(data);
        if id == BROADCAST_ID {
            self.send(id, inst::WRITE, &params)?;
            return Ok(Reply { id, data: Vec::new(), alert: false, hardware_error: None });
        }
        self.transact(id, inst::WRITE, &params, 0)
    }

    fn sync_write(&mut self, addr: u16, len: u16, items: &[(u8, Vec<u8>)]) -> Result<(), BusError> {
        let (Ok(a), Ok(l)) = (u8::try_from(addr), u8::try_from(len)) else {
            return Err(BusError::Malformed {
                id: BROADCAST_ID,
                reason: format!("address {addr}/length {len} beyond a 1.0 control table"),
            });
        };
        let mut params = vec![a, l];
        for (id, d) in items {
            if d.len() != len as usize {
                return Err(BusError::Malformed {
                    id: *id,
                    reason: format!("sync write data of {} bytes, expected {len}", d.len()),
                });
            }
            params.push(*id);
            params.extend_from_slice(d);
        }
        self.send(BROADCAST_ID, inst::SYNC_WRITE, &params)
    }

    fn sync_read(&mut self, ids: &[u8], addr: u16, len: u16) -> Result<Vec<Result<Reply, BusError>>, BusError> {
        // MX 1.0 firmware has no Sync Read: one Read per servo.
        let mut out = Vec::with_capacity(ids.len());
        for &id in ids {
            match self.read(id, addr, len) {
                Err(BusError::Io(e)) => return Err(BusError::Io(e)),
                r => out.push(r),
            }
        }
        Ok(out)
    }
}
