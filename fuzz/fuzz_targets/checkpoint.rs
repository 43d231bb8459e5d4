//! The checkpoint loader (`autotelic train --resume` on a damaged checkpoint): any bytes give
//! a loaded trainer or an error naming the file, never a panic or an allocation out of
//! proportion to the file.
//!
//! The input's first byte chooses what the rest is:
//! - bit 0 clear: byte edits of a real checkpoint (pairs of a 3-byte offset and a value, then
//!   an optional cut), which the checksums must refuse;
//! - bit 0 set: the checkpoint's state document (JSON) replaced by the rest of the input,
//!   the checksums then made to match again ([`checkpoint::reseal`]), so the fuzzer reaches
//!   the parsing and the checks beneath them (a hostile file can carry valid checksums).
//!
//! The real checkpoint is made when the target starts: a tiny run's trainer after one epoch.
#![no_main]

use std::cell::RefCell;
use std::path::Path;

use autotelic::learn::train::checkpoint;
use autotelic::learn::train::config::TrainConfig;
use autotelic::learn::train::run::Trainer;
use autotelic::trace::TraceWriter;
use libfuzzer_sys::fuzz_target;

const SEED: u64 = 7;

fn tiny() -> TrainConfig {
    TrainConfig {
        arch: "flat".parse().expect("flat"),
        n_blocks: 2,
        epochs: 1,
        cycles_per_epoch: 1,
        updates_per_cycle: 1,
        batch_size: 4,
        episode_steps: 4,
        buffer_episodes: 3,
        eval_goals_per_class: 0,
        trace_train_every: 0,
        ..TrainConfig::default()
    }
}

struct Fixture {
    trainer: Trainer,
    checkpoint: Vec<u8>,
}

fn make() -> Fixture {
    let mut trainer = Trainer::new(tiny(), SEED).expect("a trainer");
    let mut writer = TraceWriter::new(std::io::Cursor::new(Vec::new())).expect("a writer");
    writer
        .write_header(&trainer.header("fuzz"))
        .expect("header");
    trainer.epoch(0, &mut writer, |_| {}).expect("an epoch");
    let path =
        std::env::temp_dir().join(format!("autotelic-fuzz-{}.safetensors", std::process::id()));
    checkpoint::save(&mut trainer, &path).expect("saved");
    let bytes = std::fs::read(&path).expect("read back");
    let _ = std::fs::remove_file(&path);
    Fixture {
        trainer,
        checkpoint: bytes,
    }
}

thread_local! {
    static FIXTURE: RefCell<Fixture> = RefCell::new(make());
}

/// The checkpoint with its state document replaced by `document`.
fn with_document(checkpoint: &[u8], document: &[u8]) -> Option<Vec<u8>> {
    let n = u64::from_le_bytes(checkpoint.get(..8)?.try_into().ok()?) as usize;
    let header: serde_json::Value = serde_json::from_slice(checkpoint.get(8..8 + n)?).ok()?;
    let mut header = header.as_object()?.clone();
    let text = String::from_utf8_lossy(document).into_owned();
    header.insert(
        "__metadata__".into(),
        serde_json::json!({ "autotelic": text }),
    );
    let mut out = Vec::new();
    let json = serde_json::to_vec(&header).ok()?;
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(checkpoint.get(8 + n..)?);
    checkpoint::reseal(&out)
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let path = Path::new("fuzz/checkpoint.safetensors");
    FIXTURE.with(|f| {
        let mut f = f.borrow_mut();
        let bytes = if mode & 1 == 1 {
            match with_document(&f.checkpoint, rest) {
                Some(b) => b,
                None => return,
            }
        } else {
            let mut b = f.checkpoint.clone();
            let mut edits = rest.chunks_exact(4);
            for e in edits.by_ref() {
                let at = u32::from_le_bytes([e[0], e[1], e[2], 0]) as usize;
                let n = b.len();
                if let Some(x) = b.get_mut(at % n) {
                    *x = e[3];
                }
            }
            if let [a, b2, c] = edits.remainder() {
                let cut = u32::from_le_bytes([*a, *b2, *c, 0]) as usize;
                b.truncate(cut % (b.len() + 1));
            }
            b
        };
        if checkpoint::verify(&bytes, path).is_err() {
            return;
        }
        if checkpoint::peek_bytes(&bytes, path).is_ok() {
            let _ = checkpoint::load_bytes(&mut f.trainer, &bytes, path);
        }
    });
});
