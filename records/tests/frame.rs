//! The frame record: its JSON bytes and schema, and its `candump -L` line read back.

use ipc_types::{FrameDirection, FrameSample};
use records::{CandumpLine, FrameRecord, Recorded};

fn torque() -> FrameSample {
    FrameSample {
        seq: 41,
        t_ns: 12_345_678_901_234,
        period: 7,
        id: 0x00E,
        direction: FrameDirection::Tx.code(),
        extended: 0,
        rtr: 0,
        dlc: 4,
        data: [0x00, 0x00, 0x80, 0x3F, 0, 0, 0, 0],
    }
}

#[test]
fn the_json_of_a_frame_is_pinned() {
    let json = serde_json::to_string(&torque().record()).unwrap();
    assert_eq!(
        json,
        r#"{"seq":41,"t_ns":12345678901234,"period":7,"direction":1,"direction_name":"Tx","id":14,"id_hex":"00E","extended":false,"rtr":false,"dlc":4,"data":[0,0,128,63],"data_hex":"0000803F"}"#
    );
    let back: FrameRecord = serde_json::from_str(&json).unwrap();
    assert_eq!(back, FrameRecord::from(&torque()));
    // And back into the payload, unused data bytes zero, as the daemon sends them.
    assert_eq!(FrameSample::from(&back), torque());
    assert_eq!(FrameSample::SCHEMA_NAME, "balanced.FrameSample.v1");
    assert_eq!(FrameSample::SERVICE, "frames");
}

#[test]
fn the_schema_lists_every_field() {
    let schema = records::schema::<FrameRecord>();
    assert_eq!(schema["title"], "balanced.FrameSample.v1");
    let props = schema["properties"].as_object().unwrap();
    let value = serde_json::to_value(torque().record()).unwrap();
    let fields = value.as_object().unwrap();
    assert_eq!(props.len(), fields.len());
    for key in fields.keys() {
        assert!(props.contains_key(key), "{key} missing from the schema");
    }
    assert_eq!(props["data"]["type"], "array");
    assert_eq!(props["data"]["maxItems"], 8);
    assert_eq!(props["id_hex"]["type"], "string");
}

#[test]
fn candump_lines_are_pinned_and_read_back() {
    let rtr = FrameSample {
        id: 0x1ABC_DE12,
        extended: 1,
        rtr: 1,
        dlc: 8,
        direction: FrameDirection::Rx.code(),
        t_ns: 1_000_000,
        ..Default::default()
    };
    let empty_rtr = FrameSample {
        id: 0x009,
        rtr: 1,
        ..Default::default()
    };
    let cases = [
        (torque(), "(0000012345.678901) can0 00E#0000803F"),
        (rtr, "(0000000000.001000) can0 1ABCDE12#R8"),
        (empty_rtr, "(0000000000.000000) can0 009#R"),
    ];
    for (sample, line) in cases {
        let r = sample.record();
        assert_eq!(r.candump_line("can0"), line);
        let back: CandumpLine = line.parse().unwrap();
        assert_eq!(back.t_us, sample.t_ns / 1000);
        assert_eq!(back.iface, "can0");
        assert_eq!(
            (back.id, back.extended, back.rtr, back.dlc),
            (r.id, r.extended, r.rtr, r.dlc)
        );
        assert_eq!(back.data, r.data);
    }
    let r = torque().record();
    assert_eq!(r.direction_name, "Tx");
    assert_eq!(r.data, [0, 0, 0x80, 0x3F], "only the DLC's bytes");
    for bad in [
        "",
        "(1.5) can0 00E#00",
        "(0000000001.000000) can0 0E#00",
        "(0000000001.000000) can0 00E#0",
        "(0000000001.000000) can0 00E#001122334455667788",
        "0000000001.000000 can0 00E#00",
    ] {
        assert!(bad.parse::<CandumpLine>().is_err(), "{bad:?}");
    }
}
