//! Declared lengths and counts in a hostile file never drive an allocation beyond a bound
//! tied to the file's size: the test binary's allocator records the largest single
//! allocation each thread asks for, and the reader is handed files whose fields claim
//! gigabytes.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::BTreeMap;
use std::io::Cursor;

use autotelic::trace::{read_trace, Topic, TraceError, DESCRIPTOR_SET, FORMAT_VERSION};
use prost::Message;

use crate::helpers::fixture;

thread_local! {
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

/// The system allocator, noting the largest request of each thread.
pub struct Tracking;

fn note(bytes: usize) {
    let _ = LARGEST.try_with(|c| {
        if bytes > c.get() {
            c.set(bytes)
        }
    });
}

// SAFETY: every call is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for Tracking {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// `f`'s result and the largest single allocation it made on this thread.
fn largest_allocation<T>(f: impl FnOnce() -> T) -> (T, usize) {
    LARGEST.with(|c| c.set(0));
    let t = f();
    (t, LARGEST.with(|c| c.get()))
}

/// Offset of the first chunk record of an MCAP file.
fn first_chunk(bytes: &[u8]) -> usize {
    let mut at = 8;
    loop {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if bytes[at] == 0x06 {
            return at;
        }
        at += 9 + len;
    }
}

#[test]
fn a_zstd_chunk_claiming_4_gib_or_more_than_its_bytes_allow_is_refused_unallocated() {
    let good = std::fs::read(fixture("s2-bottom-up")).unwrap();
    let chunk = first_chunk(&good);
    let chunk_len = u64::from_le_bytes(good[chunk + 1..chunk + 9].try_into().unwrap());
    // Within the reader's bound: up to 64x the chunk's bytes, at least 16 MiB.
    let bound = (chunk_len * 64).max(16 << 20) as usize;
    // Reading the good file allocates about a chunk at a time.
    let (ok, baseline) = largest_allocation(|| read_trace(&good));
    assert!(ok.is_ok());
    assert!(
        baseline < 4 << 20,
        "the good file's largest allocation {baseline}"
    );
    for claim in [4u64 << 30, u64::MAX, 200 << 20, (bound as u64) + 1] {
        let mut bytes = good.clone();
        // The chunk's uncompressed size: after the prefix, the start and the end time.
        bytes[chunk + 9 + 16..chunk + 9 + 24].copy_from_slice(&claim.to_le_bytes());
        let (read, largest) = largest_allocation(|| read_trace(&bytes));
        match read {
            Err(TraceError::Corrupt { reason, .. }) => {
                assert!(reason.contains("claims"), "claim {claim}: {reason}")
            }
            other => panic!("claim {claim}: {other:?}"),
        }
        assert!(
            largest <= baseline.max(1 << 20),
            "a claim of {claim} bytes made an allocation of {largest}"
        );
    }
    // A claim inside the bound that the data does not fill: an error, and no allocation
    // beyond the bound.
    let mut bytes = good.clone();
    bytes[chunk + 9 + 16..chunk + 9 + 24].copy_from_slice(&((8u64 << 20).to_le_bytes()));
    let (read, largest) = largest_allocation(|| read_trace(&bytes));
    assert!(read.is_err(), "an 8 MiB claim of a small chunk is damage");
    assert!(largest <= bound, "{largest} > {bound}");
}

/// An MCAP file with the five autotelic channels, a valid run header, and `payload` as one
/// `topic` message, uncompressed.
fn trace_with_raw_message(topic: Topic, payload: &[u8]) -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let mut channels = BTreeMap::new();
    for t in Topic::ALL {
        let schema = w
            .add_schema(t.schema_name(), "protobuf", DESCRIPTOR_SET)
            .unwrap();
        let id = w
            .add_channel(schema, t.name(), "protobuf", &BTreeMap::new())
            .unwrap();
        channels.insert(t.name(), id);
    }
    let header = autotelic::trace::RunHeader {
        format_version: FORMAT_VERSION,
        ..Default::default()
    };
    let mut seq = 0;
    let mut put = |w: &mut mcap::Writer<_>, t: Topic, data: &[u8]| {
        let h = mcap::records::MessageHeader {
            channel_id: channels[t.name()],
            sequence: seq,
            log_time: seq as u64,
            publish_time: seq as u64,
        };
        seq += 1;
        w.write_to_known_channel(&h, data).unwrap();
    };
    put(&mut w, Topic::RunHeader, &header.encode_to_vec());
    put(&mut w, topic, payload);
    w.finish().unwrap();
    w.into_inner().into_inner()
}

#[test]
fn a_protobuf_field_claiming_2_pow_31_entries_is_refused_unallocated() {
    // varint 2^31: five bytes.
    let claim = [0x80, 0x80, 0x80, 0x80, 0x08];
    let cases: [(&str, Topic, u8); 3] = [
        // EpisodeStart.desired_goal (field 5, packed floats): 2^31 bytes, 2^29 floats.
        ("packed floats", Topic::EpisodeStart, 5 << 3 | 2),
        // EpisodeStart.initial_snapshot (field 8, bytes).
        ("bytes", Topic::EpisodeStart, 8 << 3 | 2),
        // Step.action (field 3, packed floats).
        ("step floats", Topic::Step, 3 << 3 | 2),
    ];
    for (what, topic, tag) in cases {
        let mut payload = vec![tag];
        payload.extend_from_slice(&claim);
        payload.extend_from_slice(&[0u8; 16]);
        let bytes = trace_with_raw_message(topic, &payload);
        let (read, largest) = largest_allocation(|| read_trace(&bytes));
        assert!(
            matches!(read, Err(TraceError::Decode { .. })),
            "{what}: {read:?}"
        );
        assert!(
            largest < 1 << 20,
            "{what}: a 2^31 claim made an allocation of {largest} bytes in a file of {}",
            bytes.len()
        );
    }
}

/// Regression (found by the `trace_reader` fuzz target in its first 12,000 executions): a
/// schema record outside any chunk whose encoding string claims 3.75 GB. The record's own
/// length fitted the file, but the mcap crate reserves a string's claimed length before
/// reading it, so the reader asked for 3.75 GB (libFuzzer's out-of-memory). The input is the
/// fuzzer's, 40 bytes.
#[test]
fn regression_a_schema_string_claiming_3_7_gb_is_refused_unallocated() {
    let input: [u8; 40] = [
        0x89, 0x4d, 0x43, 0x41, 0x50, 0x30, 0x0d, 0x0a, 0x03, 0x17, 0x00, 0x00, 0x00, 0x00, 0x00,
        0x00, 0x00, 0x00, 0x0f, 0x00, 0x00, 0x00, 0x00, 0xb5, 0x2f, 0x94, 0xdf, 0x64, 0x5d, 0x00,
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xce, 0x0e,
    ];
    let (read, largest) = largest_allocation(|| read_trace(&input));
    match read {
        Err(TraceError::Corrupt { reason, .. }) => {
            assert!(reason.contains("claims"), "{reason}")
        }
        other => panic!("{other:?}"),
    }
    assert!(largest < 1 << 20, "an allocation of {largest} bytes");
}

/// The same claim inside a chunk (an uncompressed one, so the record is seen as written), in
/// the channel's topic and in the chunk's compression name.
#[test]
fn a_string_claiming_gigabytes_inside_a_chunk_is_refused_unallocated() {
    let good = trace_with_raw_message(Topic::Step, &[]);
    let chunk = first_chunk(&good);
    // The chunk's compression name is "" (uncompressed): its length field, at body byte 28.
    let mut bytes = good.clone();
    bytes[chunk + 9 + 28..chunk + 9 + 32].copy_from_slice(&0xf000_0000u32.to_le_bytes());
    let (read, largest) = largest_allocation(|| read_trace(&bytes));
    assert!(
        matches!(&read, Err(TraceError::Corrupt { reason, .. }) if reason.contains("compression")),
        "{read:?}"
    );
    assert!(
        largest < 1 << 20,
        "compression name: an allocation of {largest} bytes"
    );
    // The first channel record's topic ("/run/header"), found by its bytes.
    let topic = b"/run/header";
    let at = good
        .windows(topic.len())
        .position(|w| w == topic)
        .expect("a channel topic")
        - 4;
    let mut bytes = good.clone();
    bytes[at..at + 4].copy_from_slice(&0xf000_0000u32.to_le_bytes());
    // The chunk's CRC made right again, so the record reaches the parser: the records start
    // after the empty compression name and the compressed size (body byte 40).
    let len = u64::from_le_bytes(bytes[chunk + 1..chunk + 9].try_into().unwrap()) as usize;
    let records = &bytes[chunk + 9 + 40..chunk + 9 + len];
    let crc = crc32fast::hash(records);
    bytes[chunk + 9 + 24..chunk + 9 + 28].copy_from_slice(&crc.to_le_bytes());
    let (read, largest) = largest_allocation(|| read_trace(&bytes));
    assert!(
        matches!(&read, Err(TraceError::Corrupt { reason, .. }) if reason.contains("topic")),
        "{read:?}"
    );
    assert!(largest < 1 << 20, "topic: an allocation of {largest} bytes");
}

/// Regression (found by the `trace_reader` fuzz target after 540,000 executions): a chunk
/// record inside a chunk, whose compression name claims 795 MB. The reader parsed every record
/// of a chunk, so the nested chunk's header reserved the claimed length (libFuzzer's
/// out-of-memory). Only schemas, channels and messages are parsed inside a chunk now. The
/// input is the fuzzer's (`fixtures/fuzz/`).
#[test]
fn regression_a_chunk_nested_in_a_chunk_claiming_795_mb_is_not_parsed() {
    let input = std::fs::read(
        std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("fixtures/fuzz/trace_reader-chunk-in-chunk.mcap"),
    )
    .unwrap();
    let (read, largest) = largest_allocation(|| read_trace(&input).map(|t| t.episodes.len()));
    assert!(
        largest <= 16 << 20,
        "an allocation of {largest} bytes ({read:?})"
    );
}
