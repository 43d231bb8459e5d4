//! Replaying a stream of episodes in double-buffered batches: the next batch is decoded on the
//! calling thread while a thread pool replays the current one, so decompression and decoding
//! overlap with replay, and memory holds at most two batches of decoded episodes whatever the
//! file's size (ARCHITECTURE.md's memory invariant). Each episode is replayed once and a
//! failure classified right away; its trajectory is then dropped.

use rayon::prelude::*;

use std::collections::BTreeMap;

use super::eval::{evaluate_episode, EpisodeOutcome};
use super::replay::{check_continuation, ChainLink, Divergence};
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
        Iterator::take(&mut *stream, batch_len).collect::<Result<Vec<_>, E>>()
    };
    let mut outcomes: Vec<(u64, EpisodeOutcome)> = Vec::new();
    // What each episode offers one that continues it (training cycles), by id.
    let mut links: BTreeMap<u64, ChainLink> = BTreeMap::new();
    let mut batch = read_batch(episodes)?;
    while !batch.is_empty() {
        // A continued episode against the one it continues, which the stream yielded before
        // it (in an earlier batch or earlier in this one).
        let chain_breaks: Vec<Option<Divergence>> = batch
            .iter()
            .map(|ep| {
                let link = ep.start.continues_episode.and_then(|id| links.get(&id));
                let broken = check_continuation(ep, link);
                if let Some(l) = ChainLink::of(ep) {
                    links.insert(ep.start.episode_id, l);
                }
                broken
            })
            .collect();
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
        for ((_, outcome), broken) in done.iter_mut().zip(chain_breaks) {
            if let (Some(d), None) = (broken, &outcome.verdict.divergence) {
                outcome.verdict.divergence = Some(d);
                outcome.verdict.steps_verified = 0;
                outcome.failure = None;
            }
        }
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

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicUsize, Ordering};

    use super::*;
    use crate::app::demo::{run_demo, DemoOptions};
    use crate::sim::demo::Strategy;
    use crate::sim::goals::SemanticClass;
    use crate::trace::{read_trace, TraceWriter};

    /// A demo trace of 3 blocks: two classes, `per_class` episodes each.
    fn episodes(per_class: usize) -> (WorldConfig, Vec<Episode>) {
        let world = WorldConfig {
            n_blocks: 3,
            ..WorldConfig::default()
        };
        let opts = DemoOptions {
            classes: vec![SemanticClass::C1, SemanticClass::S2],
            goal: None,
            episodes: per_class,
            seed: 11,
            strategy: Strategy::BottomUp,
            carry_max_action: crate::sim::demo::CARRY_MAX_ACTION,
            carry_ramp_per_step: crate::sim::demo::CARRY_RAMP_PER_STEP,
            world: world.clone(),
            command: "test".into(),
        };
        let mut writer = TraceWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
        run_demo(&opts, &mut writer, |_, _| {}).unwrap();
        let bytes = writer.finish().unwrap().into_inner();
        (world, read_trace(&bytes).unwrap().episodes)
    }

    #[test]
    fn batches_give_the_outcomes_of_one_by_one_replay_and_hold_two_batches_at_most() {
        let (world, eps) = episodes(5);
        let one_by_one: Vec<EpisodeOutcome> =
            eps.iter().map(|e| evaluate_episode(&world, e)).collect();
        for (threads, batch) in [(1, 1), (1, 3), (2, 4), (2, 64)] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            // Episodes pulled from the stream and handed back, to bound what is held.
            let pulled = AtomicUsize::new(0);
            let mut stream = eps.iter().cloned().map(|e| {
                pulled.fetch_add(1, Ordering::SeqCst);
                Ok::<_, ()>(e)
            });
            let progressed = AtomicUsize::new(0);
            let mut handed_back = 0usize;
            let mut most_held = 0usize;
            let outcomes = replay_in_batches(
                &world,
                &mut stream,
                &pool,
                batch,
                &|| {
                    progressed.fetch_add(1, Ordering::SeqCst);
                },
                &mut |_, _| {
                    most_held = most_held.max(pulled.load(Ordering::SeqCst) - handed_back);
                    handed_back += 1;
                },
            )
            .unwrap();
            assert_eq!(
                outcomes, one_by_one,
                "{threads} threads, batches of {batch}"
            );
            assert_eq!(handed_back, eps.len());
            assert_eq!(progressed.load(Ordering::SeqCst), eps.len());
            assert!(
                most_held <= 2 * batch,
                "{most_held} episodes held with batches of {batch}"
            );
            if batch < eps.len() / 2 {
                assert!(
                    most_held > batch,
                    "the next batch is decoded during the replay"
                );
            }
        }
    }

    #[test]
    fn a_stream_error_ends_the_replay_with_it() {
        let (world, eps) = episodes(2);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let mut stream = eps
            .iter()
            .cloned()
            .map(Ok)
            .take(3)
            .chain(std::iter::once(Err("cut")));
        let result = replay_in_batches(&world, &mut stream, &pool, 2, &|| {}, &mut |_, _| {});
        assert_eq!(result, Err("cut"));
    }
}
