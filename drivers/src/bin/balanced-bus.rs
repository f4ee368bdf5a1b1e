//! `balanced-bus`: a small tool on either bus back-end.
//!
//! ```text
//! balanced-bus dump  <BUS>             print every frame, decoded where the codecs know it
//! balanced-bus send  <BUS> <ID#DATA>   send one frame (candump syntax, `ID#R` for RTR)
//! balanced-bus echo  <BUS>             send every received frame back with id + 1; stop on 0x7FF
//! balanced-bus join  <BUS>             join, print "ready", and wait forever
//! balanced-bus stamp <BUS> <COUNT>     wait for a frame, then send COUNT frames carrying
//!                                      CLOCK_MONOTONIC nanoseconds (latency measurements)
//! ```
//! `<BUS>` is `shm:NAME` for the shared-memory bus or `can:IFACE` for a SocketCAN interface
//! (`can:vcan0`), checked by [`BusSpec::parse`] like every other program's `--bus`.
//! `BALANCED_SHM_MAX_NODES` / `BALANCED_SHM_QUEUE_LEN` override the shm bus sizes;
//! `BALANCED_BUS_CPU` pins `stamp` to one CPU.

use std::io::Write;
use std::process::ExitCode;
use std::time::Duration;

use drivers::socketcan_bus::RxFilter;
use drivers::{
    BusSpec, CanBus, CanFrame, CanId, Message, NodeMap, ShmBus, ShmBusConfig, SocketCanBus,
};

fn open(bus: &str) -> Result<Box<dyn CanBus>, String> {
    match BusSpec::parse(bus).map_err(|e| e.to_string())? {
        BusSpec::Shm(name) => {
            let endpoint = format!("balanced-bus-{}", std::process::id());
            // Sizes are minimums when the bus exists; allow asking for less than the default.
            let mut cfg = ShmBusConfig::default();
            if let Some(n) = env_usize("BALANCED_SHM_MAX_NODES") {
                cfg.max_nodes = n;
            }
            if let Some(n) = env_usize("BALANCED_SHM_QUEUE_LEN") {
                cfg.queue_len = n;
            }
            ShmBus::open(&name, &endpoint, cfg)
                .map(|b| Box::new(b) as Box<dyn CanBus>)
                .map_err(|e| e.to_string())
        }
        BusSpec::Can(iface) => SocketCanBus::open(&iface, RxFilter::All)
            .map(|b| Box::new(b) as Box<dyn CanBus>)
            .map_err(|e| e.to_string()),
    }
}

fn env_usize(name: &str) -> Option<usize> {
    std::env::var(name).ok()?.parse().ok()
}

fn parse_frame(s: &str) -> Option<CanFrame> {
    let (id, data) = s.split_once('#')?;
    let raw = u32::from_str_radix(id, 16).ok()?;
    let id = if id.len() > 3 {
        CanId::extended(raw).ok()?
    } else {
        CanId::standard(u16::try_from(raw).ok()?).ok()?
    };
    if let Some(dlc) = data.strip_prefix('R') {
        let dlc = if dlc.is_empty() { 0 } else { dlc.parse().ok()? };
        return CanFrame::new_remote(id, dlc).ok();
    }
    if data.len() % 2 != 0 || data.len() > 16 {
        return None;
    }
    let mut buf = [0u8; 8];
    for (i, b) in buf.iter_mut().enumerate().take(data.len() / 2) {
        *b = u8::from_str_radix(data.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    CanFrame::new_data(id, &buf[..data.len() / 2]).ok()
}

/// What to do, checked in full before the bus is opened.
enum Task {
    Dump,
    Send(CanFrame),
    Echo,
    Join,
    Stamp(u64),
}

const USAGE: &str =
    "usage: balanced-bus dump|send|echo|join|stamp <BUS> [ARG] (BUS: can:IFACE or shm:NAME)";

fn parse_task(args: &[String]) -> Result<(Task, &str), String> {
    let strs: Vec<&str> = args.iter().map(String::as_str).collect();
    let task =
        match strs.as_slice() {
            ["dump", _] => Task::Dump,
            ["echo", _] => Task::Echo,
            ["join", _] => Task::Join,
            ["send", _, frame] => Task::Send(parse_frame(frame).ok_or_else(|| {
                format!("send: {frame:?} is not a frame like 00E#0000C03F or 009#R")
            })?),
            ["send", _] => return Err("send needs a frame like 00E#0000C03F or 009#R".into()),
            ["stamp", _, count] => Task::Stamp(
                count
                    .parse()
                    .map_err(|_| format!("stamp: {count:?} is not a frame count"))?,
            ),
            ["stamp", _] => return Err("stamp needs a count".into()),
            _ => return Err(USAGE.into()),
        };
    Ok((task, strs[1]))
}

fn run(args: &[String]) -> Result<(), String> {
    let (task, bus) = parse_task(args)?;
    let mut b = open(bus)?;
    let out = std::io::stdout();
    match task {
        Task::Dump => {
            let map = NodeMap::default();
            loop {
                if let Some(f) = b
                    .recv_timeout(Duration::from_secs(1))
                    .map_err(|e| e.to_string())?
                {
                    match Message::decode(&f, &map) {
                        Ok(m) => println!("{f}  {m:?}"),
                        Err(e) => println!("{f}  ({e})"),
                    }
                }
            }
        }
        Task::Send(f) => b.send(&f).map_err(|e| e.to_string()),
        Task::Echo => {
            writeln!(out.lock(), "ready").map_err(|e| e.to_string())?;
            loop {
                let Some(f) = b
                    .recv_timeout(Duration::from_secs(30))
                    .map_err(|e| e.to_string())?
                else {
                    return Err("echo: no frame for 30 s".into());
                };
                if f.id() == CanId::Standard(0x7FF) {
                    return Ok(());
                }
                let id = match f.id() {
                    CanId::Standard(i) => CanId::Standard((i + 1) & 0x7FF),
                    CanId::Extended(i) => CanId::Extended((i + 1) & 0x1FFF_FFFF),
                };
                let reply = if f.is_remote() {
                    CanFrame::new_remote(id, f.dlc())
                } else {
                    CanFrame::new_data(id, f.data())
                }
                .map_err(|e| e.to_string())?;
                b.send(&reply).map_err(|e| e.to_string())?;
            }
        }
        Task::Join => {
            writeln!(out.lock(), "ready").map_err(|e| e.to_string())?;
            loop {
                std::thread::sleep(Duration::from_secs(3600));
            }
        }
        Task::Stamp(count) => {
            writeln!(out.lock(), "ready").map_err(|e| e.to_string())?;
            if b.recv_timeout(Duration::from_secs(30))
                .map_err(|e| e.to_string())?
                .is_none()
            {
                return Err("stamp: no start frame".into());
            }
            let id = CanId::Standard(0x7F0);
            if let Some(cpu) = env_usize("BALANCED_BUS_CPU") {
                // Best effort: a measurement on another CPU is still one.
                let _ = os::thread::pin_current_thread(cpu);
            }
            for _ in 0..count {
                let f = CanFrame::new_data(id, &os::clock::monotonic_ns().to_le_bytes())
                    .map_err(|e| e.to_string())?;
                b.send(&f).map_err(|e| e.to_string())?;
                // Pace like a control loop (sleeping, not spinning) so the receiver measures
                // latency, not queueing or a shared core.
                std::thread::sleep(Duration::from_micros(200));
            }
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("balanced-bus: {e}");
            ExitCode::FAILURE
        }
    }
}
