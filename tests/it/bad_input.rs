//! Everything `autotelic-report` can be handed that is not a good trace: each gets its exit code,
//! a one-line message naming the file and the problem, and no panic.

use std::collections::BTreeMap;
use std::io::Cursor;

use autotelic::trace::{
    read_trace, Topic, TraceError, DESCRIPTOR_SET, MESSAGE_ENCODING, SCHEMA_ENCODING,
};
use prost::Message as _;

use crate::helpers::{
    altered_trace, assert_one_line_error, autotelic, chunk_spans, demo_trace, flip_in_last_chunk,
    report, summary_json, TempDir, ALTERED_EPISODE, ALTERED_STEP,
};

#[test]
fn missing_path_exits_1() {
    let dir = TempDir::new("missing_path");
    let run = report(dir.path(), &["no-such-trace.mcap", "--out", "r"]);
    assert_one_line_error(&run, 1, "no-such-trace.mcap", "no such file");
    assert!(!dir.join("r").exists());
}

#[test]
fn directory_exits_1() {
    let dir = TempDir::new("directory");
    std::fs::create_dir(dir.join("a-dir.mcap")).unwrap();
    let run = report(dir.path(), &["a-dir.mcap", "--out", "r"]);
    assert_one_line_error(&run, 1, "a-dir.mcap", "is a directory");
}

#[test]
fn empty_file_exits_1() {
    let dir = TempDir::new("empty_file");
    dir.write("empty.mcap", b"");
    let run = report(dir.path(), &["empty.mcap", "--out", "r"]);
    assert_one_line_error(&run, 1, "empty.mcap", "empty");
}

#[test]
fn non_mcap_file_exits_1() {
    let dir = TempDir::new("non_mcap");
    dir.write("notes.mcap", b"these are notes, not a trace\nsecond line\n");
    let run = report(dir.path(), &["notes.mcap", "--out", "r"]);
    assert_one_line_error(&run, 1, "notes.mcap", "not an MCAP file");
}

#[test]
fn truncated_trace_reports_earlier_episodes_and_exits_3() {
    let dir = TempDir::new("truncated");
    let bytes = demo_trace();
    let spans = chunk_spans(bytes);
    assert_eq!(spans.len(), 3, "one chunk per episode");
    // Cut in the middle of the last chunk, which holds the last episode.
    let (start, end) = *spans.last().unwrap();
    let cut = start + (end - start) / 2;
    dir.write("cut.mcap", &bytes[..cut]);
    let run = report(dir.path(), &["cut.mcap", "--out", "r"]);
    assert_eq!(
        run.code, 3,
        "stdout:\n{}\nstderr:\n{}",
        run.stdout, run.stderr
    );
    assert!(run.stdout.contains("data loss"), "{}", run.stdout);
    // The reason of exit 3 on standard error too, one line naming the file.
    assert_one_line_error(&run, 3, "cut.mcap", "not verified: data loss");
    assert!(
        run.stdout.contains("verified   2 of 2 episodes bit-exact"),
        "{}",
        run.stdout
    );
    assert!(
        run.stdout.contains("NOT verified (exit 3)"),
        "{}",
        run.stdout
    );

    let s = summary_json(&dir.join("r"));
    assert_eq!(s["episodes"], 2);
    assert_eq!(s["complete_episodes"], 2);
    assert_eq!(s["verified_episodes"], 2);
    assert_eq!(s["verified_steps"], 400);
    assert_eq!(s["all_verified"], false);
    assert_eq!(s["file_bytes"], cut as u64);
    let loss = s["data_loss"].as_str().expect("data_loss is set");
    assert!(loss.contains("chunk"), "{loss}");
    assert!(
        loss.contains(&format!("{start} of {cut} bytes readable")),
        "everything before the cut chunk is readable: {loss}"
    );
    let csv = std::fs::read_to_string(dir.join("r/episodes.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 2, "{csv}");
    for (id, row) in rows.iter().enumerate() {
        assert!(row.starts_with(&format!("{id},demo,")), "{row}");
        // complete, verified
        assert!(row.contains(",200,200,true,true,"), "{row}");
    }
}

#[test]
fn any_cut_exits_3_with_one_line_and_a_report_when_a_header_survives() {
    let dir = TempDir::new("any_cut");
    let bytes = demo_trace();
    for k in 1..20 {
        let cut = bytes.len() * k / 20;
        dir.write("cut.mcap", &bytes[..cut]);
        let run = report(dir.path(), &["cut.mcap", "--out", "r", "--quiet"]);
        match run.code {
            // Cut before the run header was complete: data loss, with nothing to replay.
            3 if !run.stdout.contains("data loss") => {
                assert_one_line_error(&run, 3, "cut.mcap", "cut before its run header")
            }
            3 => {
                assert!(
                    run.stdout.contains("data loss"),
                    "cut at {cut}: {}",
                    run.stdout
                );
                // `--quiet` keeps the exit code's reason on standard error.
                assert_one_line_error(&run, 3, "cut.mcap", "data loss");
            }
            c => panic!("cut at {cut} of {}: exit {c}\n{}", bytes.len(), run.stderr),
        }
    }
}

#[test]
fn flipped_byte_in_chunk_is_a_crc_error_and_exits_3() {
    let dir = TempDir::new("flipped_crc");
    let bytes = demo_trace();

    // The chunk's stored CRC (after the 9-byte prefix and start, end, size: 24 bytes).
    let (start, _) = *chunk_spans(bytes).last().unwrap();
    let mut damaged = bytes.to_vec();
    damaged[start + 9 + 24] ^= 0x01;
    dir.write("crc-field.mcap", &damaged);
    let run = report(dir.path(), &["crc-field.mcap", "--out", "r"]);
    assert_one_line_error(&run, 3, "crc-field.mcap", "CRC mismatch in chunk");

    // A byte of the compressed records that still decompresses, to the wrong bytes.
    let damaged = flip_in_last_chunk(
        bytes,
        |e| matches!(e, TraceError::BadCrc { what, .. } if what.starts_with("chunk at offset")),
    )
    .expect("some flip inside the chunk gives a CRC error");
    dir.write("payload.mcap", &damaged);
    let run = report(dir.path(), &["payload.mcap", "--out", "r"]);
    assert_one_line_error(&run, 3, "payload.mcap", "CRC mismatch in chunk");
}

#[test]
fn mcap_from_another_program_exits_1() {
    let dir = TempDir::new("foreign_mcap");
    let mut w = mcap::Writer::new(Cursor::new(Vec::new())).unwrap();
    let schema = w
        .add_schema("robot.Odometry", "jsonschema", br#"{"type":"object"}"#)
        .unwrap();
    let channel = w
        .add_channel(schema, "/odom", "json", &BTreeMap::new())
        .unwrap();
    for i in 0..5u32 {
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: i,
            log_time: u64::from(i) * 1000,
            publish_time: u64::from(i) * 1000,
        };
        w.write_to_known_channel(&header, br#"{"x":1.0}"#).unwrap();
    }
    w.finish().unwrap();
    dir.write("odom.mcap", &w.into_inner().into_inner());
    let run = report(dir.path(), &["odom.mcap", "--out", "r"]);
    assert_one_line_error(&run, 1, "odom.mcap", "not an autotelic trace");
    assert!(run.stderr.contains("/odom"), "{}", run.stderr);
}

#[test]
fn unknown_format_version_exits_1() {
    let dir = TempDir::new("format_version");
    // The writer refuses a header of another version, so write the file with the mcap crate,
    // exactly as the format lays it out, with a good trace's header at version 99.
    let mut header = read_trace(demo_trace()).unwrap().header;
    header.format_version = 99;
    let mut w = mcap::Writer::new(Cursor::new(Vec::new())).unwrap();
    let mut channels = BTreeMap::new();
    for topic in Topic::ALL {
        let schema = w
            .add_schema(topic.schema_name(), SCHEMA_ENCODING, DESCRIPTOR_SET)
            .unwrap();
        let id = w
            .add_channel(schema, topic.name(), MESSAGE_ENCODING, &BTreeMap::new())
            .unwrap();
        channels.insert(topic, id);
    }
    let message = mcap::records::MessageHeader {
        channel_id: channels[&Topic::RunHeader],
        sequence: 0,
        log_time: 0,
        publish_time: 0,
    };
    w.write_to_known_channel(&message, &header.encode_to_vec())
        .unwrap();
    w.finish().unwrap();
    dir.write("v99.mcap", &w.into_inner().into_inner());
    let run = report(dir.path(), &["v99.mcap", "--out", "r"]);
    assert_one_line_error(&run, 1, "v99.mcap", "unsupported trace format version 99");
}

#[test]
fn altered_action_is_reported_at_its_step_and_exits_3() {
    let dir = TempDir::new("altered_action");
    dir.write("altered.mcap", &altered_trace());
    let run = report(dir.path(), &["altered.mcap", "--out", "r"]);
    assert_eq!(
        run.code, 3,
        "stdout:\n{}\nstderr:\n{}",
        run.stdout, run.stderr
    );
    let wanted = format!("episode {ALTERED_EPISODE} step {ALTERED_STEP}: world hash");
    assert!(
        run.stdout.contains(&wanted),
        "want {wanted:?} in:\n{}",
        run.stdout
    );
    assert!(run.stdout.contains("mismatches 1"), "{}", run.stdout);
    assert_one_line_error(
        &run,
        3,
        "altered.mcap",
        &format!("1 of 3 episodes diverged (first: {wanted}"),
    );

    let s = summary_json(&dir.join("r"));
    assert_eq!(s["episodes"], 3);
    assert_eq!(s["verified_episodes"], 2);
    assert_eq!(s["all_verified"], false);
    assert!(s["data_loss"].is_null());
    let d = &s["divergences"];
    assert_eq!(d.as_array().unwrap().len(), 1, "{d}");
    assert_eq!(d[0]["episode_id"], ALTERED_EPISODE as u64);
    assert_eq!(d[0]["step"], ALTERED_STEP as u64);
    assert_eq!(d[0]["quantity"], "world hash");
    // Verified up to the step before.
    assert_eq!(s["verified_steps"], 200 + ALTERED_STEP as u64 + 200);
}

#[test]
fn out_path_that_is_a_file_exits_1() {
    let dir = TempDir::new("out_is_file");
    dir.write("t.mcap", demo_trace());
    dir.write("taken", b"a file, not a directory");
    let run = report(dir.path(), &["t.mcap", "--out", "taken", "--quiet"]);
    assert_one_line_error(&run, 1, "taken", "");
}

// Usage errors.

#[test]
fn no_argument_exits_2() {
    let dir = TempDir::new("no_argument");
    let run = report(dir.path(), &[]);
    assert_eq!(run.code, 2, "{}", run.stderr);
    assert!(run.stderr.contains("<TRACES>"), "{}", run.stderr);
}

#[test]
fn unknown_flag_exits_2() {
    let dir = TempDir::new("unknown_flag");
    dir.write("t.mcap", demo_trace());
    let run = report(dir.path(), &["t.mcap", "--frobnicate"]);
    assert_eq!(run.code, 2, "{}", run.stderr);
    assert!(run.stderr.contains("--frobnicate"), "{}", run.stderr);
    assert!(
        !dir.join("reports").exists(),
        "nothing is written on a usage error"
    );
}

#[test]
fn non_numeric_jobs_exits_2() {
    let dir = TempDir::new("bad_jobs");
    dir.write("t.mcap", demo_trace());
    let run = report(dir.path(), &["t.mcap", "--jobs", "many"]);
    assert_eq!(run.code, 2, "{}", run.stderr);
}

#[test]
fn help_exits_0_and_lists_the_exit_codes() {
    let dir = TempDir::new("help");
    let run = report(dir.path(), &["--help"]);
    assert_eq!(run.code, 0, "{}", run.stderr);
    assert!(run.stdout.contains("Exit codes"), "{}", run.stdout);
    for code in [
        "0  every episode verified",
        "1  error",
        "2  usage",
        "3  divergence",
    ] {
        assert!(run.stdout.contains(code), "help should list {code:?}");
    }
}

#[test]
fn autotelic_demo_usage_errors_exit_2_and_write_nothing() {
    let dir = TempDir::new("demo_usage");
    for (args, says) in [
        (
            &["demo", "--class", "S9", "--out", "x.mcap"][..],
            "unknown class",
        ),
        (
            &["demo", "--strategy", "sideways", "--out", "x.mcap"][..],
            "unknown strategy",
        ),
        (&["demo", "--n-blocks", "9", "--out", "x.mcap"][..], "2..=6"),
        (
            &["demo", "--n-blocks", "1", "--out", "x.mcap"][..],
            "semantic goals relate pairs of blocks",
        ),
        (
            &["bench", "random-policy", "--n-blocks", "1"][..],
            "semantic goals relate pairs of blocks",
        ),
        (
            &["bench", "random-policy", "--goal-kind", "sideways"][..],
            "sideways",
        ),
        (
            &[
                "bench",
                "random-policy",
                "--goal-kind",
                "continuous",
                "--n-blocks",
                "7",
            ][..],
            "outside 1..=6",
        ),
        (
            &["demo", "--episodes", "lots", "--out", "x.mcap"][..],
            "lots",
        ),
        (&["bench", "sideways"][..], "sideways"),
        (&[][..], "Usage"),
    ] {
        let run = autotelic(dir.path(), args);
        assert_eq!(run.code, 2, "{args:?}: {}", run.stderr);
        assert!(run.stderr.contains(says), "{args:?}: {}", run.stderr);
        assert!(!dir.join("x.mcap").exists(), "{args:?} wrote a trace");
    }
}
