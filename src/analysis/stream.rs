//! Replaying a stream of episodes in double-buffered batches: the next batch is decoded on the
//! calling thread while a thread pool replays the current one, so decompression and decoding
//! overlap with replay, and memory holds at most two batches of decoded episodes whatever the
//! file's size (ARCHITECTURE.md's memory invariant). Each episode is replayed once and a
//! failure classified right away; its trajectory is then dropped.

use rayon::prelude::*;

use super::eval::{evaluate_episode, EpisodeOutcome};
use crate::sim::world::WorldConfig;
use crate::trace::Episode;

/// Episodes per batch: four per replay thread.
pub fn batch_len(threads: usize) -> usize {
    4 * threads.max(1)
}

/// Replays every episode of `episodes` with `config` on `pool`, `batch_len` at a time, calling
/// `on_replayed` with each episode and its outcome (in stream order, on the calling thread)
/// before the episode is dropped, and `on_progress` once per replayed episode (from the pool's
/// threads). Returns the outcomes in the order of the episode ids, or the stream's first error
/// (the outcomes of the batches before it are then lost to the caller, as a cut stream says).
pub fn replay_in_batches<E: Send>(
    config: &WorldConfig,
    episodes: &mut (dyn Iterator<Item = Result<Episode, E>> + Send),
    pool: &rayon::ThreadPool,
    batch_len: usize,
    on_progress: &(dyn Fn() + Sync),
    on_replayed: &mut dyn FnMut(&Episode, &EpisodeOutcome),
) -> Result<Vec<EpisodeOutcome>, E> {
    let batch_len = batch_len.max(1);
    let read_batch = |stream: &mut (dyn Iterator<Item = Result<Episode, E>> + Send)| {
        stream.by_ref().take(batch_len).collect::<Result<Vec<_>, E>>()
    };
    let mut outcomes: Vec<(u64, EpisodeOutcome)> = Vec::new();
    let mut batch = read_batch(episodes)?;
    while !batch.is_empty() {
        let mut done: Vec<(u64, EpisodeOutcome)> = Vec::new();
        let mut next = Ok(Vec::new());
        pool.in_place_scope(|scope| {
            scope.spawn(|_| {
                done = batch
                    .par_iter()
                    .map(|ep| {
                        let o = evaluate_episode(config, ep);
                        on_progress();
                        (ep.start.episode_id, o)
                    })
                    .collect();
            });
            // Decoded here while the pool replays: the second of the two batches in memory.
            next = read_batch(&mut *episodes);
        });
        for (ep, (_, outcome)) in batch.iter().zip(&done) {
            on_replayed(ep, outcome);
        }
        outcomes.extend(done);
        batch = next?;
    }
    // Episodes in the order of their ids (the stream yields them as they end).
    outcomes.sort_by_key(|(id, _)| *id);
    Ok(outcomes.into_iter().map(|(_, o)| o).collect())
}
