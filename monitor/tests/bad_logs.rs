//! Recordings that are not what they should be: cut short, written by another version, mixing
//! encodings, holding a damaged message. Reading them back names the problem and where in the
//! recording it is; nothing panics.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::process::Command;

use ipc_types::{FrameSample, StateSample};
use mcap::records::MessageHeader;
use monitor::mcap_out::McapOut;
use monitor::readback;
use records::{CdrMessage, Encoding, Recorded};

const LOG: &str = env!("CARGO_BIN_EXE_balanced-log");

fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("balanced-badlogs-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

fn state(k: u64) -> StateSample {
    StateSample {
        seq: k,
        t_ns: 1_000_000 * k,
        // Values that do not compress away, so that the file spans several chunks.
        theta: (k as f64 * 0.731).sin(),
        x_world: (k as f64).sqrt(),
        tau_right: 1.0 / (k as f64 + 1.5),
        ..Default::default()
    }
}

fn frame(k: u64, j: u64) -> FrameSample {
    FrameSample {
        seq: 3 * k + j,
        t_ns: 1_000_000 * k + 10 + j,
        period: k,
        id: 0x009,
        dlc: 8,
        data: (k * 7919 + j).to_le_bytes(),
        ..Default::default()
    }
}

/// A CDR recording of `periods` periods, states and three frames each.
fn write_cdr(path: &Path, periods: u64) {
    let mut out = McapOut::create(path, "balanced", 0, Encoding::Cdr).expect("create");
    for k in 0..periods {
        out.write(&state(k)).expect("state");
        out.write_all(&[frame(k, 0), frame(k, 1), frame(k, 2)])
            .expect("frames");
    }
    out.close().expect("close");
}

/// One channel of a hand-made file: topic, schema name, schema encoding, schema text, message
/// encoding and its messages.
type RawChannel<'a> = (&'a str, String, &'a str, Vec<u8>, &'a str, Vec<Vec<u8>>);

/// An MCAP file with the given channels.
fn write_raw(path: &Path, channels: &[RawChannel<'_>]) {
    let mut w =
        mcap::Writer::new(BufWriter::new(File::create(path).expect("create"))).expect("writer");
    for (topic, name, schema_encoding, schema, message_encoding, messages) in channels {
        let schema_id = w.add_schema(name, schema_encoding, schema).expect("schema");
        let channel_id = w
            .add_channel(schema_id, topic, message_encoding, &BTreeMap::new())
            .expect("channel");
        for (i, data) in messages.iter().enumerate() {
            let header = MessageHeader {
                channel_id,
                sequence: i as u32,
                log_time: 1_000_000 * i as u64,
                publish_time: 1_000_000 * i as u64,
            };
            w.write_to_known_channel(&header, data).expect("message");
        }
    }
    w.finish().expect("finish");
}

/// A file of one CDR state channel with the schema text `schema`.
fn write_states(path: &Path, schema: &str, messages: Vec<Vec<u8>>) {
    let channel = (
        "/balanced/state",
        StateSample::schema_name(),
        "ros2msg",
        schema.as_bytes().to_vec(),
        "cdr",
        messages,
    );
    write_raw(path, &[channel]);
}

fn cdr_of(s: &StateSample) -> Vec<u8> {
    let mut buf = Vec::new();
    s.to_cdr(&mut buf);
    buf
}

fn log_info(path: &Path) -> (Option<i32>, String) {
    let out = Command::new(LOG)
        .arg("info")
        .arg(path)
        .output()
        .expect("balanced-log info");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.code(), text)
}

#[test]
fn a_binary_log_cut_short_reads_up_to_its_last_whole_chunk_and_says_after_which_period() {
    let dir = scratch("cut");
    let whole = dir.join("whole.mcap");
    write_cdr(&whole, 20_000);
    let bytes = std::fs::read(&whole).expect("read");
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 5]).expect("write");

    let err = readback::read(&cut).expect_err("a cut file is not a finished one");
    assert!(err.to_string().contains("cut.mcap"), "{err}");
    let rec = readback::read_partial(&cut).expect("what is there reads");
    let why = rec.cut_short.expect("it says it ends early");
    let last = rec.states.last().expect("states before the cut").seq;
    assert!(last > 1000 && last < 19_000, "{last}");
    assert!(why.contains(&format!("(period {last})")), "{why}");
    assert_eq!(
        rec.states,
        (0..=last).map(|k| (&state(k)).into()).collect::<Vec<_>>()
    );
    assert!(rec
        .frames
        .iter()
        .all(|f| *f == frame(f.period, f.seq - 3 * f.period)));

    // balanced-log info names it too, and still shows what is there.
    let (code, text) = log_info(&cut);
    assert_eq!(code, Some(0), "{text}");
    assert!(
        text.contains("ends early") && text.contains(&format!("(period {last})")),
        "{text}"
    );
    // Every length of a small file: an error or a partial reading, never a panic.
    let small = dir.join("small.mcap");
    write_cdr(&small, 30);
    let bytes = std::fs::read(&small).expect("read");
    for len in (0..bytes.len()).step_by(7) {
        std::fs::write(&cut, &bytes[..len]).expect("write");
        let _ = readback::read_partial(&cut);
        let (code, text) = log_info(&cut);
        assert!(matches!(code, Some(0 | 1)), "{len} bytes: {text}");
    }
}

#[test]
fn a_schema_of_another_version_is_refused_by_name() {
    let dir = scratch("version");
    let path = dir.join("other.mcap");
    let schema = format!("{}float64 added_later\n", StateSample::schema());
    let mut message = cdr_of(&state(1));
    message.extend_from_slice(&[0; 8]);
    write_states(&path, &schema, vec![message]);
    let err = readback::read(&path)
        .expect_err("another version's schema")
        .to_string();
    assert!(
        err.contains("/balanced/state")
            && err.contains("balanced_msgs/msg/StateSample")
            && err.contains("another version"),
        "{err}"
    );
    let (code, text) = log_info(&path);
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("another version"), "{text}");
}

#[test]
fn a_log_with_both_encodings_is_refused_naming_both_channels() {
    let dir = scratch("both");
    let path = dir.join("both.mcap");
    let (cdr_name, cdr_encoding, cdr_schema) = records::schema_of::<FrameSample>(Encoding::Cdr);
    let (json_name, json_encoding, json_schema) = records::schema_of::<StateSample>(Encoding::Json);
    let mut batch = Vec::new();
    records::cdr::batch_to_cdr(&[frame(0, 0)], &mut batch);
    let json = serde_json::to_vec(&state(0).record()).expect("json");
    write_raw(
        &path,
        &[
            (
                "/balanced/state",
                json_name,
                json_encoding,
                json_schema,
                "json",
                vec![json],
            ),
            (
                "/balanced/frames",
                cdr_name,
                cdr_encoding,
                cdr_schema,
                "cdr",
                vec![batch],
            ),
        ],
    );
    let err = readback::read(&path)
        .expect_err("two encodings")
        .to_string();
    assert!(
        err.contains("mixes encodings")
            && err.contains("/balanced/state is json")
            && err.contains("/balanced/frames is cdr"),
        "{err}"
    );
    let (code, text) = log_info(&path);
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("mixes encodings"), "{text}");
}

#[test]
fn a_damaged_message_is_named_with_its_channel_place_and_field() {
    let dir = scratch("damaged");
    let path = dir.join("damaged.mcap");
    let good = cdr_of(&state(0));
    let messages = vec![good.clone(), good.clone(), good[..100].to_vec(), good];
    write_states(&path, &StateSample::schema(), messages);
    let err = readback::read(&path)
        .expect_err("a damaged message")
        .to_string();
    assert!(
        err.contains("/balanced/state")
            && err.contains("message 3 of the channel, logged at 0.002 s")
            && err.contains("truncated at field"),
        "{err}"
    );
}
