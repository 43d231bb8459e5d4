//! The trace reader from raw bytes through every episode: open, stream every episode, read the
//! metrics, the loss and the world configuration. Any input must give records or an error:
//! never a panic, a hang or an allocation out of proportion to the input.
#![no_main]

use autotelic::analysis::replay::world_config;
use autotelic::trace::{read_trace, TraceReader};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(reader) = TraceReader::from_bytes(data) {
        let _ = world_config(reader.header());
        let mut stream = reader.episodes();
        let mut steps = 0usize;
        for episode in stream.by_ref() {
            match episode {
                Ok(e) => steps += e.steps.len(),
                Err(_) => break,
            }
        }
        let _ = (
            stream.metrics().len(),
            stream.loss(),
            stream.integrity(),
            steps,
        );
    }
    // The whole-file reader walks the same records into one value.
    let _ = read_trace(data);
});
