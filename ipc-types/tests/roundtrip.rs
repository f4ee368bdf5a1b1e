//! Real iceoryx2 shared memory: a publisher and a late subscriber, and the command service.

use iceoryx2::port::update_connections::UpdateConnections;
use ipc_types::services::{
    create_command_service, create_topic, node, open_command_service, subscribe,
};
use ipc_types::*;

fn names(test: &str) -> ServiceNames {
    ServiceNames::new(&format!("ipc-test-{}-{test}", std::process::id())).unwrap()
}

#[test]
fn a_late_subscriber_gets_the_last_state_and_then_every_new_one() {
    let names = names("state");
    let daemon = node("daemon").unwrap();
    let publisher = create_topic::<StateSample>(&daemon, &names)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    for seq in 0..5 {
        publisher
            .send_copy(StateSample {
                seq,
                theta: 0.01 * seq as f64,
                ..Default::default()
            })
            .unwrap();
    }
    let monitor = node("monitor").unwrap();
    let subscriber = subscribe::<StateSample>(&monitor, &names).unwrap();
    publisher.update_connections().unwrap();
    let first = subscriber
        .receive()
        .unwrap()
        .expect("history delivers the last sample");
    assert_eq!(first.seq, 4);
    publisher
        .send_copy(StateSample {
            seq: 5,
            ..Default::default()
        })
        .unwrap();
    assert_eq!(subscriber.receive().unwrap().map(|s| s.seq), Some(5));
    assert!(subscriber.receive().unwrap().is_none());
}

#[test]
fn opening_a_service_nobody_created_says_so() {
    let names = names("absent");
    let monitor = node("monitor").unwrap();
    let err = subscribe::<LoopStatsSample>(&monitor, &names).unwrap_err();
    assert!(matches!(err, IpcError::NotRunning { .. }), "{err}");
    assert!(err.to_string().contains("is the daemon running"), "{err}");
}

#[test]
fn commands_get_answers() {
    let names = names("command");
    let daemon = node("daemon").unwrap();
    let server = create_command_service(&daemon, &names)
        .unwrap()
        .server_builder()
        .create()
        .unwrap();
    let client_node = node("client").unwrap();
    let client = open_command_service(&client_node, &names)
        .unwrap()
        .client_builder()
        .create()
        .unwrap();
    let pending = client
        .send_copy(CommandRequest {
            kind: CommandKind::SetVelocity.code(),
            v: 9.0,
            ..Default::default()
        })
        .unwrap();
    let request = server.receive().unwrap().expect("request arrives");
    assert_eq!(request.payload().v, 9.0);
    request
        .send_copy(CommandResponse {
            accepted: 0,
            mode: Mode::Running.code(),
            reason: FixedText::new("v = 9 m/s exceeds reference.max_speed_m_s = 0.5"),
            ..Default::default()
        })
        .unwrap();
    let response = pending.receive().unwrap().expect("response arrives");
    assert_eq!(response.accepted, 0);
    assert!(response.reason.as_str().contains("max_speed_m_s"));
}

#[test]
fn prefixes_are_validated() {
    assert!(ServiceNames::new("robot-2_a").is_ok());
    for bad in ["", "a/b", "a b", "ü"] {
        assert!(
            matches!(ServiceNames::new(bad), Err(IpcError::InvalidPrefix(_))),
            "{bad:?}"
        );
    }
    assert_eq!(ServiceNames::new("r1").unwrap().state(), "r1/state");
}

#[test]
fn a_frames_subscriber_holds_a_burst_of_frames_between_drains() {
    let names = names("frames");
    let daemon = node("daemon-frames").unwrap();
    let publisher = create_topic::<FrameSample>(&daemon, &names)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let logger = node("logger-frames").unwrap();
    let subscriber = subscribe::<FrameSample>(&logger, &names).unwrap();
    publisher.update_connections().unwrap();
    let burst = services::FRAME_SUBSCRIBER_BUFFER as u64;
    for seq in 0..burst {
        publisher
            .send_copy(FrameSample {
                seq,
                id: 0x009,
                direction: FrameDirection::Rx.code(),
                dlc: 8,
                data: [seq as u8; 8],
                ..Default::default()
            })
            .unwrap();
    }
    let mut got = Vec::new();
    while let Some(s) = subscriber.receive().unwrap() {
        got.push(s.seq);
    }
    assert_eq!(got, (0..burst).collect::<Vec<_>>(), "none lost");
}
