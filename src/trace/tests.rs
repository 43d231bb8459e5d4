//! Unit tests of the trace module.

use std::{collections::BTreeMap, io::Cursor};

use prost::Message as _;

use super::*;

// ---------------------------------------------------------------------------------------------
// Sample records

/// A tiny deterministic generator (xorshift64*), so the tests do not depend on other modules.
struct Gen(u64);

impl Gen {
    fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// Uniform in [-1, 1).
    fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    }

    fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.next_u64() as u8).collect()
    }
}

/// Bit patterns that a decimal or a value-based encoding would lose.
const SPECIAL_BITS: [u32; 9] = [
    0x7fc0_0001, // quiet NaN with a payload
    0xffc0_1234, // negative quiet NaN with a payload
    0x7f80_0001, // signalling NaN
    0x8000_0000, // -0.0
    0x0000_0001, // smallest subnormal
    0x807f_ffff, // largest negative subnormal
    0x7f80_0000, // +inf
    0xff7f_ffff, // -f32::MAX
    0x3eaa_aaab, // 1/3 rounded
];

fn special_floats() -> Vec<f32> {
    SPECIAL_BITS.iter().map(|&b| f32::from_bits(b)).collect()
}

fn header() -> RunHeader {
    RunHeader {
        format_version: FORMAT_VERSION,
        program: "autotelic".into(),
        crate_version: env!("CARGO_PKG_VERSION").into(),
        crate_versions: vec![
            NameVersion {
                name: "rapier3d".into(),
                version: "0.36.0".into(),
            },
            NameVersion {
                name: "nalgebra".into(),
                version: "0.34.0".into(),
            },
        ],
        run_seed: 0xdead_beef_0123_4567,
        seeds: vec![
            NamedSeed {
                name: "world".into(),
                seed: 1,
            },
            NamedSeed {
                name: "policy".into(),
                seed: u64::MAX,
            },
        ],
        config_json: r#"{"epochs":3,"lr":0.001}"#.into(),
        n_blocks: 3,
        goal_kind: GoalKind::Semantic as i32,
        world_config_json: r#"{"dt":0.04}"#.into(),
        matmul_kernel: String::new(),
        created_by_command: "autotelic train --seed 7".into(),
        processes: Some(3),
        workers_per_process: Some(2),
        mpi_library: "Open MPI v4.1.4".into(),
    }
}

fn start(id: u64, g: &mut Gen) -> EpisodeStart {
    let mut desired_goal = special_floats();
    desired_goal.push(g.unit());
    EpisodeStart {
        episode_id: id,
        phase: Phase::Train as i32,
        goal_kind: GoalKind::Semantic as i32,
        goal_class: format!("S{}", id % 5),
        desired_goal,
        reset_seed: id * 1000 + 7,
        reset_kind: "semantic".into(),
        continues_episode: None,
        initial_snapshot: g.bytes(64),
        initial_observation: (0..8).map(|_| g.unit()).collect(),
        initial_achieved_goal: vec![0.0, -0.0, 1.0],
        policy: "scripted:bottom-up".into(),
        epoch: (id / 2) as u32,
    }
}

fn step(id: u64, t: u32, g: &mut Gen) -> Step {
    let mut observation: Vec<f32> = (0..8).map(|_| g.unit()).collect();
    observation.extend(special_floats());
    Step {
        episode_id: id,
        t,
        action: vec![g.unit(), g.unit(), -0.0, f32::from_bits(0x0000_0001)],
        observation,
        achieved_goal: vec![f32::from_bits(0x7fc0_0001), 0.0, 1.0],
        reward: Some(if t % 2 == 0 { -0.0 } else { -1.0 }),
        // Either hash: the older field on even steps, the newer on odd ones.
        world_hash: if t % 2 == 0 {
            blake3::hash(&t.to_le_bytes()).as_bytes().to_vec()
        } else {
            Vec::new()
        },
        world_xxh3: if t % 2 == 1 {
            xxhash_rust::xxh3::xxh3_128(&t.to_le_bytes())
                .to_be_bytes()
                .to_vec()
        } else {
            Vec::new()
        },
    }
}

fn end(id: u64, steps: u32) -> EpisodeEnd {
    EpisodeEnd {
        episode_id: id,
        steps,
        success_last_step: id % 2 == 0,
        success_ever: true,
        final_achieved_goal: special_floats(),
        return_sum: Some(f32::from_bits(0xffc0_1234)),
    }
}

fn metrics(epoch: u32) -> EpochMetrics {
    EpochMetrics {
        epoch,
        class_rates: vec![
            ClassRate {
                class_name: "S1".into(),
                success_rate: Some(0.5),
                n: 10,
            },
            ClassRate {
                class_name: "S~3".into(),
                success_rate: Some(f32::NAN),
                n: 0,
            },
        ],
        global_success_rate: Some(-0.0),
        metrics: vec![
            Metric {
                name: "loss/critic".into(),
                value: Some(f64::from_bits(0x7ff0_0000_0000_0001)),
            },
            Metric {
                name: "throughput/steps_per_s".into(),
                value: Some(-0.0),
            },
            Metric {
                name: "unset".into(),
                value: None,
            },
        ],
    }
}

/// The records of a small run: `n_episodes` sequential episodes of `n_steps` steps, with epoch
/// metrics after every second episode.
fn script(n_episodes: u64, n_steps: u32) -> Vec<TraceRecord> {
    let mut g = Gen(0x1234_5678_9abc_def1);
    let mut records = vec![TraceRecord::Header(header())];
    for id in 0..n_episodes {
        records.push(TraceRecord::EpisodeStart(start(id, &mut g)));
        for t in 0..n_steps {
            records.push(TraceRecord::Step(step(id, t, &mut g)));
        }
        records.push(TraceRecord::EpisodeEnd(end(id, n_steps)));
        if id % 2 == 1 {
            records.push(TraceRecord::EpochMetrics(metrics((id / 2) as u32)));
        }
    }
    records
}

fn write_with<W: std::io::Write + std::io::Seek>(
    writer: &mut TraceWriter<W>,
    records: &[TraceRecord],
) {
    for record in records {
        match record {
            TraceRecord::Header(h) => writer.write_header(h),
            TraceRecord::EpisodeStart(s) => writer.start_episode(s),
            TraceRecord::Step(s) => writer.step(s),
            TraceRecord::EpisodeEnd(e) => writer.end_episode(e),
            TraceRecord::EpochMetrics(m) => writer.write_metrics(m),
        }
        .expect("writing a valid record");
    }
}

fn write_records(records: &[TraceRecord], options: TraceWriterOptions) -> Vec<u8> {
    let mut writer = TraceWriter::with_options(Cursor::new(Vec::new()), options).unwrap();
    write_with(&mut writer, records);
    writer.finish().unwrap().into_inner()
}

fn write_script(records: &[TraceRecord]) -> Vec<u8> {
    write_records(records, TraceWriterOptions::default())
}

/// The episodes and metrics a sequential script describes.
fn expected(records: &[TraceRecord]) -> (Vec<Episode>, Vec<EpochMetrics>) {
    let mut episodes: Vec<Episode> = Vec::new();
    let mut metrics = Vec::new();
    for record in records {
        match record {
            TraceRecord::Header(_) => {}
            TraceRecord::EpisodeStart(s) => episodes.push(Episode {
                start: s.clone(),
                steps: Vec::new(),
                end: None,
            }),
            TraceRecord::Step(s) => episodes.last_mut().unwrap().steps.push(s.clone()),
            TraceRecord::EpisodeEnd(e) => episodes.last_mut().unwrap().end = Some(e.clone()),
            TraceRecord::EpochMetrics(m) => metrics.push(m.clone()),
        }
    }
    (episodes, metrics)
}

/// The exact bytes of an episode: protobuf stores every float as its bit pattern, so equal
/// encodings mean bit-identical values (where `==` fails on NaN).
fn episode_bits(e: &Episode) -> Vec<Vec<u8>> {
    let mut out = vec![e.start.encode_to_vec()];
    out.extend(e.steps.iter().map(|s| s.encode_to_vec()));
    out.push(e.end.as_ref().map_or(vec![], |e| e.encode_to_vec()));
    out
}

fn assert_same_episodes(got: &[Episode], want: &[Episode]) {
    assert_eq!(got.len(), want.len(), "number of episodes");
    for (g, w) in got.iter().zip(want) {
        assert_eq!(
            episode_bits(g),
            episode_bits(w),
            "episode {}",
            w.start.episode_id
        );
    }
}

fn assert_same_metrics(got: &[EpochMetrics], want: &[EpochMetrics]) {
    let bits = |m: &[EpochMetrics]| m.iter().map(|m| m.encode_to_vec()).collect::<Vec<_>>();
    assert_eq!(bits(got), bits(want));
}

/// A plain MCAP file with the autotelic schemas and channels and the given raw messages.
fn raw_trace(messages: &[(Topic, Vec<u8>)]) -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let mut channels = BTreeMap::new();
    for topic in Topic::ALL {
        let schema = w
            .add_schema(topic.schema_name(), SCHEMA_ENCODING, DESCRIPTOR_SET)
            .unwrap();
        let channel = w
            .add_channel(schema, topic.name(), MESSAGE_ENCODING, &BTreeMap::new())
            .unwrap();
        channels.insert(topic, channel);
    }
    for (i, (topic, data)) in messages.iter().enumerate() {
        let header = mcap::records::MessageHeader {
            channel_id: channels[topic],
            sequence: i as u32,
            log_time: i as u64,
            publish_time: i as u64,
        };
        w.write_to_known_channel(&header, data).unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// Offsets of the chunks of a complete file: (start, end) of each chunk record.
fn chunk_spans(bytes: &[u8]) -> Vec<(u64, u64)> {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    summary
        .chunk_indexes
        .iter()
        .map(|c| (c.chunk_start_offset, c.chunk_start_offset + c.chunk_length))
        .collect()
}

fn summary_start(bytes: &[u8]) -> u64 {
    mcap::read::footer(bytes).unwrap().summary_start
}

// ---------------------------------------------------------------------------------------------
// Format

/// Just enough of `google.protobuf.FileDescriptorSet` to list the messages.
#[derive(Clone, PartialEq, prost::Message)]
struct FdsLite {
    #[prost(message, repeated, tag = "1")]
    file: Vec<FileLite>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct FileLite {
    #[prost(string, optional, tag = "2")]
    package: Option<String>,
    #[prost(message, repeated, tag = "4")]
    message_type: Vec<MessageLite>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct MessageLite {
    #[prost(string, optional, tag = "1")]
    name: Option<String>,
}

#[test]
fn descriptor_set_declares_every_topic_message() {
    let fds = FdsLite::decode(DESCRIPTOR_SET).unwrap();
    let names: Vec<String> = fds
        .file
        .iter()
        .flat_map(|f| {
            let package = f.package.clone().unwrap_or_default();
            f.message_type
                .iter()
                .map(move |m| format!("{package}.{}", m.name.clone().unwrap_or_default()))
        })
        .collect();
    for topic in Topic::ALL {
        assert!(names.iter().any(|n| n == topic.schema_name()), "{names:?}");
        assert!(topic.schema_name().starts_with(PACKAGE));
        assert_eq!(Topic::from_name(topic.name()), Some(topic));
    }
}

#[test]
fn round_trip_every_record_bit_exactly() {
    let records = script(5, 7);
    let bytes = write_script(&records);
    let trace = read_trace(&bytes).unwrap();
    let (episodes, metrics) = expected(&records);
    assert_eq!(trace.header, header());
    assert_same_episodes(&trace.episodes, &episodes);
    assert_same_metrics(&trace.metrics, &metrics);
    assert_eq!(trace.loss, None);

    // And explicitly, bit by bit, on the special values.
    let step = &trace.episodes[3].steps[4];
    let obs_bits: Vec<u32> = step.observation[8..].iter().map(|x| x.to_bits()).collect();
    assert_eq!(obs_bits, SPECIAL_BITS);
    assert_eq!(step.action[2].to_bits(), 0x8000_0000);
    assert_eq!(step.action[3].to_bits(), 1);
    assert_eq!(
        trace.episodes[0].steps[0].reward.map(f32::to_bits),
        Some(0x8000_0000)
    );
    let end = trace.episodes[1].end.as_ref().unwrap();
    assert_eq!(end.return_sum.map(f32::to_bits), Some(0xffc0_1234));
    let m = &trace.metrics[0];
    assert_eq!(m.global_success_rate.map(f32::to_bits), Some(0x8000_0000));
    assert_eq!(
        m.metrics[0].value.map(f64::to_bits),
        Some(0x7ff0_0000_0000_0001)
    );
    assert_eq!(
        m.metrics[1].value.map(f64::to_bits),
        Some(0x8000_0000_0000_0000)
    );
    assert_eq!(m.metrics[2].value, None);
}

#[test]
fn same_records_give_byte_identical_files() {
    let records = script(4, 6);
    let a = write_script(&records);
    let b = write_script(&records);
    assert_eq!(a, b);
    let c = write_records(
        &records,
        TraceWriterOptions {
            zstd_level: None,
            ..Default::default()
        },
    );
    assert_eq!(
        c,
        write_records(
            &records,
            TraceWriterOptions {
                zstd_level: None,
                ..Default::default()
            }
        )
    );
    assert_ne!(a, c);
}

#[test]
fn mcap_metadata_is_fixed_and_times_are_logical() {
    let records = script(2, 3);
    let bytes = write_script(&records);
    let mut headers = 0;
    for record in mcap::read::LinearReader::new(&bytes).unwrap() {
        if let mcap::records::Record::Header(h) = record.unwrap() {
            assert_eq!(h.profile, "");
            assert_eq!(h.library, LIBRARY);
            headers += 1;
        }
    }
    assert_eq!(headers, 1);

    // Times: the header at 0, then one step period per step, nothing else.
    let period = TraceWriterOptions::default().step_period_ns;
    let times: Vec<(String, u64)> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.topic.clone(), m.log_time)
        })
        .collect();
    let want: Vec<(&str, u64)> = vec![
        ("/run/header", 0),
        ("/episode/start", 0),
        ("/episode/step", period),
        ("/episode/step", 2 * period),
        ("/episode/step", 3 * period),
        ("/episode/end", 3 * period),
        ("/episode/start", 3 * period),
        ("/episode/step", 4 * period),
        ("/episode/step", 5 * period),
        ("/episode/step", 6 * period),
        ("/episode/end", 6 * period),
        ("/epoch/metrics", 6 * period),
    ];
    let times: Vec<(&str, u64)> = times.iter().map(|(t, n)| (t.as_str(), *n)).collect();
    assert_eq!(times, want);
}

#[test]
fn generic_mcap_readers_decode_traces_with_every_crc_present() {
    let records = script(3, 4);
    let bytes = write_script(&records);

    // The mcap crate's own reader, validating every CRC.
    let options = mcap::sans_io::LinearReaderOptions::default()
        .with_validate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_check_finishes_after_end_magic(true);
    let mut reader = mcap::sans_io::LinearReader::new_with_options(options);
    reader.insert(bytes.len()).copy_from_slice(&bytes);
    reader.notify_read(bytes.len());
    let mut chunk_crcs = Vec::new();
    let mut data_crc = None;
    let mut summary_crc = None;
    while let Some(event) = reader.next_event() {
        match event.unwrap() {
            mcap::sans_io::LinearReadEvent::ReadRequest(_) => reader.notify_read(0),
            mcap::sans_io::LinearReadEvent::Record { opcode, data } => {
                match mcap::parse_record(opcode, data).unwrap() {
                    mcap::records::Record::ChunkIndex(_) => {}
                    mcap::records::Record::DataEnd(d) => data_crc = Some(d.data_section_crc),
                    mcap::records::Record::Footer(f) => summary_crc = Some(f.summary_crc),
                    _ => {}
                }
            }
        }
    }
    for record in mcap::read::LinearReader::new(&bytes).unwrap() {
        if let mcap::records::Record::Chunk { header, .. } = record.unwrap() {
            assert_eq!(header.compression, "zstd");
            chunk_crcs.push(header.uncompressed_crc);
        }
    }
    assert_eq!(
        chunk_crcs.len(),
        3 + 1,
        "a chunk per episode, and one for the last metrics"
    );
    assert!(chunk_crcs.iter().all(|&c| c != 0));
    assert!(data_crc.is_some_and(|c| c != 0));
    assert!(summary_crc.is_some_and(|c| c != 0));

    // Linked messages: schema names, encodings, descriptor.
    let mut count = 0;
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let topic = Topic::from_name(&message.channel.topic).unwrap();
        let schema = message.channel.schema.as_ref().unwrap();
        assert_eq!(schema.name, topic.schema_name());
        assert_eq!(schema.encoding, "protobuf");
        assert_eq!(&schema.data[..], DESCRIPTOR_SET);
        assert_eq!(message.channel.message_encoding, "protobuf");
        count += 1;
    }
    assert_eq!(count, records.len());

    // Our reader checked the same CRCs.
    let trace = read_trace(&bytes).unwrap();
    assert_eq!(
        trace.integrity,
        Integrity {
            chunks: 4,
            chunk_crcs_checked: 4,
            data_section_crc_checked: true,
            summary_crc_checked: true,
            complete: true,
            foreign_messages: 0,
        }
    );
}

// ---------------------------------------------------------------------------------------------
// Truncation

#[test]
fn truncated_file_gives_earlier_episodes_and_flags_the_loss() {
    let records = script(4, 5);
    let bytes = write_script(&records);
    let (episodes, metrics) = expected(&records);
    let chunks = chunk_spans(&bytes);
    // Header and episode 0, episode 1, metrics 0, episode 2, episode 3, metrics 1.
    assert_eq!(chunks.len(), 6);
    let len = bytes.len() as u64;

    struct Case {
        cut: u64,
        episodes: usize,
        metrics: usize,
        valid_up_to: u64,
        data_section_complete: bool,
    }
    let cases = [
        // Right after the first chunk (before its message indexes).
        Case {
            cut: chunks[0].1,
            episodes: 1,
            metrics: 0,
            valid_up_to: chunks[0].1,
            data_section_complete: false,
        },
        // In the middle of the second chunk: its records are lost.
        Case {
            cut: (chunks[1].0 + chunks[1].1) / 2,
            episodes: 1,
            metrics: 0,
            valid_up_to: chunks[1].0,
            data_section_complete: false,
        },
        // One byte short of the end of episode 2's chunk.
        Case {
            cut: chunks[3].1 - 1,
            episodes: 2,
            metrics: 1,
            valid_up_to: chunks[3].0,
            data_section_complete: false,
        },
        // Inside the message indexes after episode 3's chunk.
        Case {
            cut: chunks[4].1 + 3,
            episodes: 4,
            metrics: 1,
            valid_up_to: chunks[4].1,
            data_section_complete: false,
        },
        // In the summary section: nothing is lost.
        Case {
            cut: summary_start(&bytes) + 40,
            episodes: 4,
            metrics: 2,
            valid_up_to: 0, // checked below
            data_section_complete: true,
        },
        // Inside the closing magic.
        Case {
            cut: len - 3,
            episodes: 4,
            metrics: 2,
            valid_up_to: len - 8,
            data_section_complete: true,
        },
    ];
    for case in cases {
        let trace = read_trace(&bytes[..case.cut as usize])
            .unwrap_or_else(|e| panic!("cut at {}: {e}", case.cut));
        assert_same_episodes(&trace.episodes, &episodes[..case.episodes]);
        assert_same_metrics(&trace.metrics, &metrics[..case.metrics]);
        let loss = trace.loss.expect("loss flagged");
        assert_eq!(loss.file_len, case.cut);
        assert_eq!(
            loss.data_section_complete, case.data_section_complete,
            "{loss:?}"
        );
        if case.valid_up_to != 0 {
            assert_eq!(loss.valid_up_to, case.valid_up_to, "{loss:?}");
        }
        assert!(loss.valid_up_to <= case.cut);
        assert_eq!(loss.lost_bytes(), case.cut - loss.valid_up_to);
        assert!(loss.incomplete_episodes.is_empty());
        assert!(!trace.integrity.complete);
        assert!(!loss.reason.is_empty());
    }
}

#[test]
fn episode_cut_after_a_mid_episode_flush_is_returned_incomplete() {
    let mut g = Gen(99);
    let mut writer = TraceWriter::new(Cursor::new(Vec::new())).unwrap();
    writer.write_header(&header()).unwrap();
    writer.start_episode(&start(0, &mut g)).unwrap();
    writer.step(&step(0, 0, &mut g)).unwrap();
    writer.end_episode(&end(0, 1)).unwrap();
    writer.start_episode(&start(1, &mut g)).unwrap();
    let steps: Vec<Step> = (0..3).map(|t| step(1, t, &mut g)).collect();
    for s in &steps {
        writer.step(s).unwrap();
    }
    writer.flush().unwrap();
    writer.step(&step(1, 3, &mut g)).unwrap();
    let bytes = writer.finish().unwrap().into_inner();

    let chunks = chunk_spans(&bytes);
    assert_eq!(chunks.len(), 3);
    let trace = read_trace(&bytes[..chunks[2].0 as usize + 20]).unwrap();
    assert_eq!(trace.episodes.len(), 2);
    assert!(trace.episodes[0].end.is_some());
    let want = Episode {
        start: trace.episodes[1].start.clone(),
        steps,
        end: None,
    };
    assert_same_episodes(&trace.episodes[1..], &[want]);
    assert_eq!(trace.loss.unwrap().incomplete_episodes, vec![1]);

    // The complete file has the fourth step, the episode is still open, and nothing is lost.
    let trace = read_trace(&bytes).unwrap();
    assert_eq!(trace.episodes[1].steps.len(), 4);
    assert_eq!(trace.episodes[1].end, None);
    assert_eq!(trace.loss, None);
}

#[test]
fn every_truncation_length_gives_records_or_an_error() {
    let records = script(3, 3);
    let bytes = write_script(&records);
    let (episodes, metrics) = expected(&records);
    let first_chunk_end = chunk_spans(&bytes)[0].1 as usize;
    let mut last_episodes = 0;
    for cut in 0..bytes.len() {
        match read_trace(&bytes[..cut]) {
            Ok(trace) => {
                assert!(cut >= first_chunk_end, "cut {cut}");
                let n = trace.episodes.len();
                assert!(
                    n >= last_episodes,
                    "cut {cut}: fewer episodes than a shorter cut"
                );
                last_episodes = n;
                assert_same_episodes(&trace.episodes, &episodes[..n]);
                assert_same_metrics(&trace.metrics, &metrics[..trace.metrics.len()]);
                let loss = trace.loss.expect("a cut file has a loss");
                assert_eq!(loss.file_len, cut as u64);
            }
            Err(TraceError::Empty) => assert_eq!(cut, 0),
            Err(TraceError::CutBeforeHeader { .. }) => {
                assert!(cut < first_chunk_end, "cut {cut}")
            }
            Err(e) => panic!("cut {cut}: {e}"),
        }
        // The streaming reader agrees.
        if let Ok(reader) = TraceReader::from_bytes(&bytes[..cut]) {
            let streamed: Result<Vec<Episode>, _> = reader.episodes().collect();
            assert_eq!(streamed.unwrap().len(), last_episodes, "cut {cut}");
        }
    }
    assert_eq!(last_episodes, 3);
}

// ---------------------------------------------------------------------------------------------
// Corruption

#[test]
fn every_flipped_byte_is_an_error() {
    let records = script(2, 3);
    let bytes = write_script(&records);
    let (episodes, metrics) = expected(&records);
    let original = read_trace(&bytes).unwrap();
    let mut errors = 0;
    let mut tries = 0;
    for pos in 0..bytes.len() {
        for mask in [0x01u8, 0x80] {
            let mut damaged = bytes.clone();
            damaged[pos] ^= mask;
            tries += 1;
            match read_trace(&damaged) {
                Err(e) => {
                    assert!(!e.to_string().contains('\n'));
                    errors += 1;
                }
                // Only possible if the flip zeroed a CRC field, which turns its check off.
                Ok(trace) => {
                    assert_same_episodes(&trace.episodes, &episodes);
                    assert_same_metrics(&trace.metrics, &metrics);
                    assert!(
                        trace.integrity != original.integrity,
                        "flip {mask:#04x} at {pos} went unnoticed"
                    );
                }
            }
        }
    }
    println!(
        "{errors} of {tries} single-bit flips in a {} B trace are errors",
        bytes.len()
    );
    assert!(errors > 0);
}

#[test]
fn flipped_byte_in_a_chunk_is_a_bad_crc() {
    let records = script(2, 3);

    // In an uncompressed chunk's records.
    let plain = write_records(
        &records,
        TraceWriterOptions {
            zstd_level: None,
            ..Default::default()
        },
    );
    let (start, end) = chunk_spans(&plain)[1];
    let mut damaged = plain.clone();
    damaged[(end - 10) as usize] ^= 0x04;
    match read_trace(&damaged) {
        Err(TraceError::BadCrc {
            what,
            saved,
            calculated,
        }) => {
            assert_eq!(what, format!("chunk at offset {start}"));
            assert_ne!(saved, calculated);
        }
        other => panic!("expected BadCrc, got {other:?}"),
    }

    // In a zstd chunk's stored CRC (prefix 9 bytes, then start, end, size: 24 bytes).
    let bytes = write_script(&records);
    let (start, _) = chunk_spans(&bytes)[0];
    let mut damaged = bytes.clone();
    damaged[start as usize + 9 + 24] ^= 0x10;
    match read_trace(&damaged) {
        Err(TraceError::BadCrc { what, .. }) => {
            assert_eq!(what, format!("chunk at offset {start}"))
        }
        other => panic!("expected BadCrc, got {other:?}"),
    }

    // In a zstd chunk's compressed data: a CRC or decompression error.
    let (start, end) = chunk_spans(&bytes)[1];
    let mut damaged = bytes.clone();
    damaged[((start + end) / 2) as usize] ^= 0x20;
    match read_trace(&damaged) {
        Err(TraceError::BadCrc { what, .. }) => {
            assert_eq!(what, format!("chunk at offset {start}"))
        }
        Err(TraceError::BadChunk { offset, .. }) => assert_eq!(offset, start),
        other => panic!("expected a chunk error, got {other:?}"),
    }
}

#[test]
fn flipped_byte_outside_chunks_is_a_data_or_summary_crc_error() {
    let bytes = write_script(&script(2, 3));
    // The message indexes after the first chunk are only covered by the data-section CRC.
    let (_, end) = chunk_spans(&bytes)[0];
    let mut damaged = bytes.clone();
    damaged[end as usize + 12] ^= 0x01;
    match read_trace(&damaged) {
        Err(TraceError::BadCrc { what, .. }) => assert!(what.starts_with("data section"), "{what}"),
        other => panic!("expected a data-section BadCrc, got {other:?}"),
    }
    // The summary's schema names.
    let mut damaged = bytes.clone();
    damaged[summary_start(&bytes) as usize + 20] ^= 0x01;
    match read_trace(&damaged) {
        Err(TraceError::BadCrc { what, .. }) => assert!(what.starts_with("summary"), "{what}"),
        other => panic!("expected a summary BadCrc, got {other:?}"),
    }
    // Bytes after the closing magic.
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(matches!(
        read_trace(&longer),
        Err(TraceError::Corrupt { .. })
    ));
}

#[test]
fn empty_and_non_mcap_inputs_are_rejected() {
    assert!(matches!(read_trace(b""), Err(TraceError::Empty)));
    match read_trace(b"hello, this is not an mcap file") {
        Err(TraceError::NotMcap { first_bytes }) => assert_eq!(&first_bytes, b"hello, this is n"),
        other => panic!("expected NotMcap, got {other:?}"),
    }
    assert!(matches!(
        read_trace(b"\x89MCX"),
        Err(TraceError::NotMcap { .. })
    ));
    // A prefix of the magic is a truncated file.
    assert!(matches!(
        read_trace(&mcap::MAGIC[..5]),
        Err(TraceError::CutBeforeHeader { .. })
    ));
}

#[test]
fn mcap_with_other_schemas_is_not_an_autotelic_trace() {
    let mut w = mcap::Writer::new(Cursor::new(Vec::new())).unwrap();
    let schema = w.add_schema("foo.Bar", "jsonschema", b"{}").unwrap();
    let channel = w
        .add_channel(schema, "/chatter", "json", &BTreeMap::new())
        .unwrap();
    for i in 0..3 {
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: i,
            log_time: i as u64,
            publish_time: i as u64,
        };
        w.write_to_known_channel(&header, b"{\"x\":1}").unwrap();
    }
    w.finish().unwrap();
    let bytes = w.into_inner().into_inner();
    match read_trace(&bytes) {
        Err(TraceError::NotAnAutotelicTrace { topics }) => assert_eq!(topics, ["/chatter"]),
        other => panic!("expected NotAnAutotelicTrace, got {other:?}"),
    }

    // An MCAP without any channel.
    let mut w = mcap::Writer::new(Cursor::new(Vec::new())).unwrap();
    w.finish().unwrap();
    let bytes = w.into_inner().into_inner();
    assert!(matches!(
        read_trace(&bytes),
        Err(TraceError::NotAnAutotelicTrace { topics }) if topics.is_empty()
    ));

    // An autotelic topic with another schema.
    let mut w = mcap::Writer::new(Cursor::new(Vec::new())).unwrap();
    let schema = w.add_schema("foo.Step", "protobuf", b"").unwrap();
    w.add_channel(schema, "/episode/step", "protobuf", &BTreeMap::new())
        .unwrap();
    w.finish().unwrap();
    let bytes = w.into_inner().into_inner();
    assert!(matches!(
        read_trace(&bytes),
        Err(TraceError::SchemaMismatch { .. })
    ));
}

#[test]
fn unknown_format_version_is_rejected() {
    let mut h = header();
    h.format_version = 99;
    let bytes = raw_trace(&[(Topic::RunHeader, h.encode_to_vec())]);
    match read_trace(&bytes) {
        Err(TraceError::UnsupportedVersion { found, supported }) => {
            assert_eq!((found, supported), (99, FORMAT_VERSION))
        }
        other => panic!("expected UnsupportedVersion, got {other:?}"),
    }
    // The writer refuses to write one.
    let mut writer = TraceWriter::new(Cursor::new(Vec::new())).unwrap();
    assert!(matches!(
        writer.write_header(&h),
        Err(TraceError::UnsupportedVersion { found: 99, .. })
    ));
}

#[test]
fn records_breaking_the_format_rules_are_rejected() {
    let mut g = Gen(5);
    let h = (Topic::RunHeader, header().encode_to_vec());
    let s0 = (Topic::EpisodeStart, start(0, &mut g).encode_to_vec());
    let step = |id, t, g: &mut Gen| (Topic::Step, step(id, t, g).encode_to_vec());

    type Messages = Vec<(Topic, Vec<u8>)>;
    let cases: Vec<(Messages, &str)> = vec![
        (vec![s0.clone()], "no run header"),
        (vec![h.clone(), h.clone()], "a second /run/header"),
        (vec![h.clone(), step(0, 0, &mut g)], "which is not open"),
        (
            vec![h.clone(), s0.clone(), step(0, 1, &mut g)],
            "expected t=0",
        ),
        (
            vec![h.clone(), s0.clone(), s0.clone()],
            "starts a second time",
        ),
        (
            vec![
                h.clone(),
                s0.clone(),
                (Topic::EpisodeEnd, end(0, 2).encode_to_vec()),
            ],
            "ends with steps=2",
        ),
        (
            vec![h.clone(), (Topic::Step, vec![0xff, 0xff])],
            "cannot decode",
        ),
    ];
    for (messages, want) in cases {
        let err = read_trace(&raw_trace(&messages)).unwrap_err().to_string();
        assert!(err.contains(want), "{err:?} should mention {want:?}");
    }
}

// ---------------------------------------------------------------------------------------------
// Writer and streaming reader

#[test]
fn writer_rejects_out_of_order_calls() {
    let mut g = Gen(1);
    let mut w = TraceWriter::new(Cursor::new(Vec::new())).unwrap();
    let out_of_order = |r: Result<(), TraceError>| matches!(r, Err(TraceError::OutOfOrder { .. }));
    assert!(out_of_order(w.start_episode(&start(0, &mut g))));
    w.write_header(&header()).unwrap();
    assert!(out_of_order(w.write_header(&header())));
    assert!(out_of_order(w.step(&step(0, 0, &mut g))));
    w.start_episode(&start(0, &mut g)).unwrap();
    assert!(out_of_order(w.start_episode(&start(0, &mut g))));
    assert!(out_of_order(w.step(&step(0, 1, &mut g))));
    w.step(&step(0, 0, &mut g)).unwrap();
    assert!(out_of_order(w.end_episode(&end(0, 2))));
    assert_eq!(w.open_episodes(), vec![0]);
    w.end_episode(&end(0, 1)).unwrap();
    assert!(out_of_order(w.end_episode(&end(0, 1))));
    assert!(w.open_episodes().is_empty());
    w.finish().unwrap();
}

#[test]
fn interleaved_episodes_keep_the_order_of_their_starts() {
    let mut g = Gen(3);
    let mut w = TraceWriter::new(Cursor::new(Vec::new())).unwrap();
    w.write_header(&header()).unwrap();
    w.start_episode(&start(10, &mut g)).unwrap();
    w.start_episode(&start(4, &mut g)).unwrap();
    for t in 0..3 {
        w.step(&step(4, t, &mut g)).unwrap();
        w.step(&step(10, t, &mut g)).unwrap();
    }
    w.end_episode(&end(4, 3)).unwrap();
    w.end_episode(&end(10, 3)).unwrap();
    let bytes = w.finish().unwrap().into_inner();

    let trace = read_trace(&bytes).unwrap();
    let ids: Vec<u64> = trace.episodes.iter().map(|e| e.start.episode_id).collect();
    assert_eq!(ids, [10, 4]);
    assert!(trace
        .episodes
        .iter()
        .all(|e| e.steps.len() == 3 && e.end.is_some()));
    // The stream yields them as they complete.
    let streamed: Vec<u64> = TraceReader::from_bytes(&bytes)
        .unwrap()
        .episodes()
        .map(|e| e.unwrap().start.episode_id)
        .collect();
    assert_eq!(streamed, [4, 10]);
}

#[test]
fn stream_yields_the_same_episodes_as_read_trace() {
    let records = script(5, 4);
    let bytes = write_script(&records);
    let (episodes, metrics) = expected(&records);
    let reader = TraceReader::from_bytes(&bytes).unwrap();
    assert_eq!(reader.header(), &header());
    let mut stream = reader.episodes();
    let streamed: Vec<Episode> = stream.by_ref().map(|e| e.unwrap()).collect();
    assert_same_episodes(&streamed, &episodes);
    assert_same_metrics(stream.metrics(), &metrics);
    assert_eq!(stream.loss(), None);
    assert!(stream.integrity().complete);

    // Records one at a time.
    let mut reader = TraceReader::from_bytes(&bytes).unwrap();
    let mut n = 1; // the header
    while let Some(record) = reader.next_record().unwrap() {
        assert!(!matches!(record, TraceRecord::Header(_)));
        n += 1;
    }
    assert_eq!(n, records.len());

    // On a cut file: the complete episodes, then the loss.
    let cut = chunk_spans(&bytes)[4].0 as usize + 10;
    let mut stream = TraceReader::from_bytes(&bytes[..cut]).unwrap().episodes();
    let streamed: Vec<Episode> = stream.by_ref().map(|e| e.unwrap()).collect();
    assert_same_episodes(&streamed, &episodes[..3]);
    assert_eq!(stream.loss().unwrap().valid_up_to, chunk_spans(&bytes)[4].0);
}

#[test]
fn file_written_so_far_is_readable_while_the_writer_runs() {
    let dir = std::env::temp_dir().join(format!("autotelic-trace-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.mcap");
    let mut g = Gen(11);
    let mut w = TraceWriter::create(&path).unwrap();
    w.write_header(&header()).unwrap();
    for id in 0..2 {
        w.start_episode(&start(id, &mut g)).unwrap();
        for t in 0..50 {
            w.step(&step(id, t, &mut g)).unwrap();
        }
        w.end_episode(&end(id, 50)).unwrap();
    }
    // An episode in flight, as when the process is killed.
    w.start_episode(&start(2, &mut g)).unwrap();
    for t in 0..50 {
        w.step(&step(2, t, &mut g)).unwrap();
    }
    let trace = read_trace_file(&path).unwrap();
    assert_eq!(trace.episodes.len(), 2);
    assert!(trace.episodes.iter().all(|e| e.end.is_some()));
    assert!(trace.loss.is_some());

    w.end_episode(&end(2, 50)).unwrap();
    w.finish().unwrap();
    let trace = read_trace_file(&path).unwrap();
    assert_eq!(trace.episodes.len(), 3);
    assert_eq!(trace.loss, None);
    std::fs::remove_dir_all(&dir).unwrap();

    match read_trace_file(dir.join("missing.mcap")) {
        Err(e @ TraceError::Io { .. }) => assert!(e.to_string().contains("missing.mcap")),
        other => panic!("expected Io, got {other:?}"),
    }
}

#[test]
fn error_messages_are_one_line() {
    let errors = [
        read_trace(b"").unwrap_err(),
        read_trace(b"not mcap at all").unwrap_err(),
        read_trace(&mcap::MAGIC[..3]).unwrap_err(),
        TraceError::BadCrc {
            what: "chunk at offset 1234".into(),
            saved: 1,
            calculated: 2,
        },
        TraceError::UnsupportedVersion {
            found: 99,
            supported: 1,
        },
        TraceError::NotAnAutotelicTrace {
            topics: vec!["/a".into()],
        },
    ];
    for e in errors {
        let text = e.to_string();
        assert!(!text.contains('\n') && !text.is_empty(), "{text:?}");
    }
}

// ---------------------------------------------------------------------------------------------
// Size

/// One episode as a rollout of the world would produce it: 85-float observations where most
/// values (resting blocks) stay put and a few (gripper, carried block) move smoothly, a 30-float
/// binary semantic goal, a 4-float action, a 32-byte hash.
fn representative_episode(id: u64, n_steps: u32, g: &mut Gen) -> Vec<TraceRecord> {
    let base: Vec<f32> = (0..85).map(|_| g.unit()).collect();
    let goal: Vec<f32> = (0..30).map(|i| (i % 3 == 0) as u8 as f32).collect();
    let mut records = vec![TraceRecord::EpisodeStart(EpisodeStart {
        episode_id: id,
        phase: Phase::Train as i32,
        goal_kind: GoalKind::Semantic as i32,
        goal_class: "S3".into(),
        desired_goal: goal.clone(),
        reset_seed: id,
        reset_kind: "semantic".into(),
        continues_episode: None,
        initial_snapshot: Vec::new(),
        initial_observation: base.clone(),
        initial_achieved_goal: goal.clone(),
        policy: "sac:stochastic".into(),
        epoch: 0,
    })];
    for t in 0..n_steps {
        let time = t as f32 * 0.04;
        let observation: Vec<f32> = base
            .iter()
            .enumerate()
            .map(|(i, &b)| {
                if i < 25 {
                    b + (time * (1.0 + i as f32)).sin() * 0.1
                } else {
                    b
                }
            })
            .collect();
        let mut achieved_goal = goal.clone();
        achieved_goal[(t / 50) as usize % 30] = 1.0;
        records.push(TraceRecord::Step(Step {
            episode_id: id,
            t,
            action: (0..4).map(|_| g.unit()).collect(),
            observation,
            achieved_goal,
            reward: Some(-1.0),
            world_hash: Vec::new(),
            world_xxh3: g.bytes(16),
        }));
    }
    records.push(TraceRecord::EpisodeEnd(EpisodeEnd {
        episode_id: id,
        steps: n_steps,
        success_last_step: false,
        success_ever: false,
        final_achieved_goal: goal,
        return_sum: Some(-(n_steps as f32)),
    }));
    records
}

#[test]
fn bytes_per_step() {
    const EPISODES: u64 = 10;
    const STEPS: u32 = 200;
    let mut g = Gen(2024);
    let mut records = vec![TraceRecord::Header(header())];
    let empty = write_script(&records);
    for id in 0..EPISODES {
        records.extend(representative_episode(id, STEPS, &mut g));
    }
    let n_steps = (EPISODES * STEPS as u64) as f64;
    let protobuf: usize = records
        .iter()
        .map(|r| match r {
            TraceRecord::Step(s) => s.encoded_len(),
            _ => 0,
        })
        .sum();
    let zstd = write_script(&records);
    let plain = write_records(
        &records,
        TraceWriterOptions {
            zstd_level: None,
            ..Default::default()
        },
    );
    let per_step = |file: &[u8]| (file.len() - empty.len()) as f64 / n_steps;

    // Worst case: every observation value changes every step (white noise).
    let noisy: Vec<TraceRecord> = records
        .iter()
        .map(|r| match r {
            TraceRecord::Step(s) => TraceRecord::Step(Step {
                observation: (0..85).map(|_| g.unit()).collect(),
                ..s.clone()
            }),
            r => r.clone(),
        })
        .collect();
    let noisy_file = write_script(&noisy);
    println!(
        "trace size, {EPISODES} episodes x {STEPS} steps (85-float observation, 30-float goal, \
         4-float action, 16-byte hash), per step including episode start/end and indexes: \
         zstd {:.1} B, uncompressed {:.1} B (protobuf Step alone {:.1} B); white-noise \
         observations, zstd: {:.1} B",
        per_step(&zstd),
        per_step(&plain),
        protobuf as f64 / n_steps,
        per_step(&noisy_file)
    );
    assert!(per_step(&zstd) < per_step(&plain));
    assert_eq!(read_trace(&zstd).unwrap().episodes.len(), EPISODES as usize);
}
