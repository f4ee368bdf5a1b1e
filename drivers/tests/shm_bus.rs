//! The shm bus: conformance suite, multiple processes over real shared memory, drop counting,
//! dead-node cleanup.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

use common::{recv, run_conformance, WAIT};
use drivers::{CanBus, CanFrame, CanId, ShmBus, ShmBusConfig, ShmOpenError};

/// Unique per test process and test, so parallel runs never share a bus.
fn bus_name(test: &str) -> String {
    format!("test-{}-{test}", std::process::id())
}

fn open(bus: &str, who: &str, cfg: ShmBusConfig) -> ShmBus {
    ShmBus::open(bus, &format!("{who}-{}", std::process::id()), cfg)
        .unwrap_or_else(|e| panic!("open {bus}: {e}"))
}

fn spawn_tool(args: &[&str], cfg: ShmBusConfig) -> Child {
    let mut c = Command::new(env!("CARGO_BIN_EXE_balanced-bus"))
        .args(args)
        .env("BALANCED_SHM_MAX_NODES", cfg.max_nodes.to_string())
        .env("BALANCED_SHM_QUEUE_LEN", cfg.queue_len.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn balanced-bus");
    let mut line = String::new();
    BufReader::new(c.stdout.as_mut().expect("stdout"))
        .read_line(&mut line)
        .expect("read ready line");
    assert_eq!(line.trim(), "ready", "child did not come up");
    c
}

#[test]
fn conformance() {
    run_conformance(|check| {
        let bus = bus_name(&format!("conf-{check}"));
        (
            open(&bus, "a", ShmBusConfig::default()),
            open(&bus, "b", ShmBusConfig::default()),
        )
    });
}

#[test]
fn frames_cross_process_boundaries() {
    let bus = bus_name("xproc");
    let mut me = open(&bus, "parent", ShmBusConfig::default());
    let mut child = spawn_tool(&["echo", &format!("shm:{bus}")], ShmBusConfig::default());
    for i in 0..50u16 {
        let f = CanFrame::new_data(CanId::Standard(0x200 + 2 * i), &i.to_le_bytes()).unwrap();
        me.send(&f).unwrap();
        let back = recv(&mut me);
        assert_eq!(back.id(), CanId::Standard(0x201 + 2 * i));
        assert_eq!(back.data(), &i.to_le_bytes());
    }
    me.send(&CanFrame::new_data(CanId::Standard(0x7FF), &[]).unwrap())
        .unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "echo child failed: {status}");
    assert_eq!(me.stats().frames_in, 50);
    assert_eq!(me.stats().drops, 0);
}

#[test]
fn ten_endpoints_each_see_all_others() {
    let bus = bus_name("ten");
    let mut eps: Vec<ShmBus> = (0..10)
        .map(|i| open(&bus, &format!("ep{i}"), ShmBusConfig::default()))
        .collect();
    for (i, ep) in eps.iter_mut().enumerate() {
        ep.send(&CanFrame::new_data(CanId::Standard(i as u16), &[i as u8]).unwrap())
            .unwrap();
    }
    for (i, ep) in eps.iter_mut().enumerate() {
        let mut seen = Vec::new();
        while let Some(f) = ep.try_recv().unwrap() {
            seen.push(f.data()[0] as usize);
        }
        seen.sort_unstable();
        let expected: Vec<usize> = (0..10).filter(|&j| j != i).collect();
        assert_eq!(seen, expected, "endpoint {i}");
    }
}

#[test]
fn slow_receiver_loses_oldest_and_counts_drops() {
    let bus = bus_name("drops");
    let cfg = ShmBusConfig {
        max_nodes: 4,
        queue_len: 16,
    };
    let mut a = open(&bus, "a", cfg);
    let mut b = open(&bus, "b", cfg);
    // b must know a's sequence before the burst to count what it misses.
    a.send(&CanFrame::new_data(CanId::Standard(1), &[]).unwrap())
        .unwrap();
    assert!(b.recv_timeout(WAIT).unwrap().is_some());
    for i in 0..300u16 {
        a.send(&CanFrame::new_data(CanId::Standard(2), &i.to_le_bytes()).unwrap())
            .unwrap();
    }
    let mut got = Vec::new();
    while let Some(f) = b.try_recv().unwrap() {
        got.push(u16::from_le_bytes([f.data()[0], f.data()[1]]));
    }
    assert_eq!(got.len(), 16, "queue is bounded");
    assert_eq!(
        got.first(),
        Some(&284),
        "the oldest frames are the ones lost"
    );
    assert_eq!(got.last(), Some(&299));
    assert_eq!(b.stats().drops, 284);
}

/// Dead (crashed, not cleaned up) iceoryx2 nodes with this name.
fn dead_nodes_named(name: &str) -> usize {
    use iceoryx2::node::{NodeState, NodeView};
    use iceoryx2::prelude::*;
    let mut n = 0;
    let config = ipc_types::root::IpcRoot::get()
        .expect("iceoryx2 root")
        .iceoryx2();
    Node::<ipc_threadsafe::Service>::list(config, |state| {
        if let NodeState::Dead(view) = &state {
            if view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == name)
            {
                n += 1;
            }
        }
        CallbackProgression::Continue
    })
    .expect("list nodes");
    n
}

#[test]
fn crashed_process_does_not_block_the_next_endpoint() {
    let bus = bus_name("crash");
    // Room for exactly two endpoints: the parent and one more.
    let cfg = ShmBusConfig {
        max_nodes: 2,
        queue_len: 8,
    };
    let _parent = open(&bus, "parent", cfg);
    let mut child = spawn_tool(&["join", &format!("shm:{bus}")], cfg);
    let child_name = format!("balanced-bus-{}", child.id());
    // SIGKILL: the child gets no chance to release its node, ports or slot.
    child.kill().unwrap();
    child.wait().unwrap();
    // Another test in this process may already have cleaned it up; otherwise it is dead now.
    let dead_before = dead_nodes_named(&child_name);
    let late = match ShmBus::open(&bus, &format!("late-{}", std::process::id()), cfg) {
        Ok(b) => b,
        Err(e) => panic!("the crashed endpoint's slot was not reclaimed: {e}"),
    };
    // iceoryx2 0.10 also reclaims dead nodes itself while a node is created or a service is
    // opened, so `late.dead_nodes_cleaned()` may be 0; what matters is that nothing is left.
    assert_eq!(dead_nodes_named(&child_name), 0, "dead node left behind");
    eprintln!(
        "dead before: {dead_before}, cleaned by open: {}",
        late.dead_nodes_cleaned()
    );
}

#[test]
fn full_bus_is_a_clear_error_not_a_hang() {
    let bus = bus_name("full");
    let cfg = ShmBusConfig {
        max_nodes: 1,
        queue_len: 8,
    };
    let _only = open(&bus, "only", cfg);
    let e = ShmBus::open(&bus, "second", cfg).unwrap_err();
    assert!(
        matches!(e, ShmOpenError::Full { .. } | ShmOpenError::Other { .. }),
        "{e}"
    );
}

#[test]
fn other_users_bus_is_refused_with_a_clear_error() {
    // Needs root to act as another user; everywhere else there is no second user to be.
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: needs root to run a child as another user");
        return;
    }
    use std::os::unix::process::CommandExt;
    let bus = bus_name("perm");
    let _mine = open(&bus, "owner", ShmBusConfig::default());
    // nobody pointed at this user's iceoryx2 root (by default it would get a root of its own
    // and never meet this bus at all).
    let root = ipc_types::root::IpcRoot::get().unwrap();
    let config = std::env::temp_dir().join(format!("balanced-perm-{}.toml", std::process::id()));
    std::fs::write(
        &config,
        format!(
            "[global]\nroot-path = \"{}\"\nprefix = \"{}\"\n",
            root.dir().display(),
            root.prefix()
        ),
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_balanced-bus"))
        .args(["send", &format!("shm:{bus}"), "123#01"])
        .env(ipc_types::root::CONFIG_ENV, &config)
        .uid(65534)
        .gid(65534)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .output()
        .expect("spawn as nobody");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "another user joined a private bus");
    let _ = std::fs::remove_file(&config);
    // The message names the root and both users.
    assert!(
        err.contains(root.dir().to_str().unwrap())
            && err.contains("root (uid 0)")
            && err.contains("nobody (uid 65534)"),
        "unclear error: {err}"
    );
}

/// The wire as a raw iceoryx2 subscriber sees it: one `send_batch` of 20 frames is three
/// samples of 8, 8 and 4 frames numbered 0, 8 and 16; one `send` is a sample of one.
#[test]
fn a_batch_is_one_sample_per_eight_frames() {
    use drivers::shm::{ShmCanFrames, SLOTS};
    use iceoryx2::prelude::*;
    let bus = bus_name("wire");
    let mut a = open(&bus, "a", ShmBusConfig::default());
    let node = ipc_types::services::node(&format!("raw-{}", std::process::id())).unwrap();
    let service = node
        .service_builder(&ServiceName::new(a.service_name()).unwrap())
        .publish_subscribe::<ShmCanFrames>()
        .open()
        .expect("the bus's service, with this payload type");
    let raw = service.subscriber_builder().create().unwrap();
    let frames: Vec<CanFrame> = (0..20u16)
        .map(|k| CanFrame::new_data(CanId::Standard(k), &[k as u8]).unwrap())
        .collect();
    let mut results = vec![Ok(()); frames.len()];
    // The subscriber needs the publisher's connection before a sample can reach it.
    let deadline = std::time::Instant::now() + WAIT;
    let mut samples = Vec::new();
    while samples.is_empty() {
        assert!(std::time::Instant::now() < deadline, "no sample arrived");
        a.send(&frames[0]).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(5));
        while let Some(s) = raw.receive().unwrap() {
            samples.push(*s.payload());
        }
    }
    let single = samples.last().unwrap();
    assert_eq!(single.count, 1);
    let next = single.seq + 1;
    a.send_batch(&frames, &mut results);
    assert!(results.iter().all(|r| r.is_ok()));
    let mut batch = Vec::new();
    while batch.len() < 3 {
        assert!(
            std::time::Instant::now() < deadline,
            "{} samples",
            batch.len()
        );
        while let Some(s) = raw.receive().unwrap() {
            batch.push(*s.payload());
        }
    }
    let shape: Vec<(u64, u32)> = batch.iter().map(|s| (s.seq - next, s.count)).collect();
    assert_eq!(shape, [(0, 8), (8, 8), (16, 4)]);
    assert_eq!(SLOTS, 8);
    for (k, f) in frames.iter().enumerate() {
        let slot = &batch[k / SLOTS].frames[k % SLOTS];
        assert_eq!(
            (slot.id, slot.len, slot.data[0]),
            (f.id().raw(), 1, k as u8)
        );
    }
    assert!(batch[2].frames[4..].iter().all(|s| s.id == 0 && s.len == 0));
}
