//! Replaying a stream of episodes on a thread pool: the calling thread decodes episodes and
//! hands them out one at a time while the pool's threads replay them, each taking the next as
//! soon as it is done (no batch waits for its slowest episode), so decompression and decoding
//! overlap with replay. At most `max_held` decoded episodes are in memory at once, whatever the
//! file's size (ARCHITECTURE.md's memory invariant): the calling thread reads ahead only that
//! far past the oldest episode not yet handed back. Each episode is replayed once and a failure
//! classified right away; its trajectory is then dropped.

use std::collections::BTreeMap;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::{mpsc, Mutex};

use super::eval::{evaluate_episode, EpisodeOutcome};
use super::replay::{check_continuation, ChainLink, Divergence, VerifiedEnd};
use crate::sim::world::WorldConfig;
use crate::trace::Episode;

/// Decoded episodes held at most: eight per replay thread (the memory of the two batches of
/// four per thread that an earlier, batch-synchronous version held).
pub fn episodes_held(threads: usize) -> usize {
    8 * threads.max(1)
}

/// What a replay thread sends back: the episode's place in the stream, the episode, and its
/// outcome (or the panic that evaluating it raised, resumed on the calling thread).
type Replayed = (usize, Episode, std::thread::Result<EpisodeOutcome>);

/// Replays every episode of `episodes` with `config` on `pool`'s threads, holding at most
/// `max_held` decoded episodes, calling `on_replayed` with each episode and its outcome (in
/// stream order, on the calling thread) before the episode is dropped, and `on_progress` once
/// per replayed episode (from the pool's threads). Returns the outcomes in the order of the
/// episode ids, or the stream's first error (the episodes before it are replayed and handed
/// to `on_replayed`, but their outcomes are then lost to the caller, as a cut stream says).
///
/// Panics when called from one of `pool`'s own threads (it waits for them, so one of them
/// waiting could deadlock the pool).
pub fn replay_stream<E: Send>(
    config: &WorldConfig,
    episodes: &mut (dyn Iterator<Item = Result<Episode, E>> + Send),
    pool: &rayon::ThreadPool,
    max_held: usize,
    on_progress: &(dyn Fn() + Sync),
    on_replayed: &mut dyn FnMut(&Episode, &EpisodeOutcome),
) -> Result<Vec<EpisodeOutcome>, E> {
    assert!(
        pool.current_thread_index().is_none(),
        "replay_stream waits for the pool's threads: call it from outside the pool"
    );
    let max_held = max_held.max(1);
    let mut outcomes: Vec<(u64, EpisodeOutcome)> = Vec::new();
    let mut stream_error = None;
    let (job_sender, job_receiver) = mpsc::channel::<(usize, Episode, Option<VerifiedEnd>)>();
    let job_receiver = Mutex::new(job_receiver);
    let (done_sender, done_receiver) = mpsc::channel::<Replayed>();
    pool.in_place_scope(|scope| {
        // The job sender is owned by this closure: if it unwinds, dropping the sender ends the
        // replay threads' loops once they have emptied the queue (at most `max_held`
        // episodes), so the scope can finish and pass the panic on.
        let job_sender = job_sender;
        for _ in 0..pool.current_num_threads().max(1) {
            let done_sender = done_sender.clone();
            let job_receiver = &job_receiver;
            scope.spawn(move |_| loop {
                // The lock is held only while waiting for the next episode.
                let job = job_receiver
                    .lock()
                    .unwrap_or_else(|poisoned| poisoned.into_inner())
                    .recv();
                let Ok((place, episode, continued)) = job else {
                    break; // the stream is done
                };
                // Every episode handed out comes back, even when evaluating it or reporting it
                // panics: the calling thread waits for each one and resumes the panic.
                let outcome = catch_unwind(AssertUnwindSafe(|| {
                    let outcome = evaluate_episode(config, &episode, continued);
                    on_progress();
                    outcome
                }));
                if done_sender.send((place, episode, outcome)).is_err() {
                    break;
                }
            });
        }
        drop(done_sender);
        // What each episode offers one that continues it (training cycles), by id; and the
        // chain breaks found when an episode was read, by its place in the stream.
        let mut links: BTreeMap<u64, ChainLink> = BTreeMap::new();
        let mut chain_breaks: BTreeMap<usize, Divergence> = BTreeMap::new();
        // A continued episode is replayed only after the one it continues: from its snapshot
        // when that hashes to the other's verified end, else not at all (`replay::VerifiedEnd`).
        // The one it continues is the last episode of that id read before it, as in
        // `replay_in_order`, found by its place in the stream, so that the end it is checked
        // against does not depend on which replay thread finishes first (a hostile trace may
        // repeat an id). The place of each id's last episode read; the ends of the episodes
        // replayed, by place; the continued episodes waiting, by the place they wait for.
        let mut last_place_of: BTreeMap<u64, usize> = BTreeMap::new();
        let mut end_at: BTreeMap<usize, Option<VerifiedEnd>> = BTreeMap::new();
        let mut deferred: BTreeMap<usize, Vec<(usize, Episode)>> = BTreeMap::new();
        let send = |place: usize, episode: Episode, continued: Option<VerifiedEnd>| {
            job_sender
                .send((place, episode, continued))
                .expect("the replay threads wait for episodes until the stream ends");
        };
        // Episodes replayed but not yet handed back (an earlier one is still being replayed).
        let mut waiting: BTreeMap<usize, (Episode, EpisodeOutcome)> = BTreeMap::new();
        let (mut read, mut handed_back) = (0usize, 0usize);
        let mut more = true;
        loop {
            while more && read - handed_back < max_held {
                match episodes.next() {
                    Some(Ok(episode)) => {
                        // A continued episode against the one it continues, which the stream
                        // yielded before it.
                        let link = episode
                            .start
                            .continues_episode
                            .and_then(|id| links.get(&id));
                        if let Some(broken) = check_continuation(&episode, link) {
                            chain_breaks.insert(read, broken);
                        }
                        if let Some(l) = ChainLink::of(&episode) {
                            links.insert(episode.start.episode_id, l);
                        }
                        // Waits when the episode it continues is read but not replayed yet
                        // (it came earlier, so it is replayed or waits itself: no deadlock).
                        let previous = episode
                            .start
                            .continues_episode
                            .and_then(|id| last_place_of.get(&id).copied());
                        last_place_of.insert(episode.start.episode_id, read);
                        match previous.map(|at| (at, end_at.get(&at).copied())) {
                            None => send(read, episode, None),
                            Some((_, Some(end))) => send(read, episode, end),
                            Some((at, None)) => {
                                deferred.entry(at).or_default().push((read, episode))
                            }
                        }
                        read += 1;
                    }
                    Some(Err(e)) => {
                        stream_error = Some(e);
                        more = false;
                    }
                    None => more = false,
                }
            }
            if handed_back == read {
                break;
            }
            let (place, episode, outcome) = done_receiver
                .recv()
                .expect("every episode handed out comes back");
            let outcome = outcome.unwrap_or_else(|panic| resume_unwind(panic));
            let end = outcome.verdict.verified_end;
            end_at.insert(place, end);
            for (later, next) in deferred.remove(&place).unwrap_or_default() {
                send(later, next, end);
            }
            waiting.insert(place, (episode, outcome));
            while let Some((episode, mut outcome)) = waiting.remove(&handed_back) {
                if let Some(d) = chain_breaks.remove(&handed_back) {
                    if outcome.verdict.divergence.is_none() {
                        outcome.verdict.divergence = Some(d);
                        outcome.verdict.steps_verified = 0;
                        outcome.failure = None;
                    }
                }
                on_replayed(&episode, &outcome);
                outcomes.push((episode.start.episode_id, outcome));
                handed_back += 1;
            }
        }
    });
    if let Some(e) = stream_error {
        return Err(e);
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
            policy: crate::app::demo::DemoPolicy::Scripted,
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
    fn the_stream_gives_the_outcomes_of_one_by_one_replay_and_holds_what_it_may() {
        let (world, eps) = episodes(5);
        let one_by_one: Vec<EpisodeOutcome> = eps
            .iter()
            .map(|e| evaluate_episode(&world, e, None))
            .collect();
        for (threads, held) in [(1, 1), (1, 3), (2, 4), (2, 64)] {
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
            let outcomes = replay_stream(
                &world,
                &mut stream,
                &pool,
                held,
                &|| {
                    progressed.fetch_add(1, Ordering::SeqCst);
                },
                &mut |_, _| {
                    most_held = most_held.max(pulled.load(Ordering::SeqCst) - handed_back);
                    handed_back += 1;
                },
            )
            .unwrap();
            assert_eq!(outcomes, one_by_one, "{threads} threads, {held} held");
            assert_eq!(handed_back, eps.len());
            assert_eq!(progressed.load(Ordering::SeqCst), eps.len());
            assert!(
                most_held <= held,
                "{most_held} episodes held with at most {held} allowed"
            );
            if held < eps.len() / 2 {
                assert_eq!(
                    most_held, held,
                    "the stream is read ahead during the replay"
                );
            }
        }
    }

    /// A panic on a replay thread (here in the progress callback) reaches the caller instead
    /// of leaving it waiting for an episode that never comes back; run on a watchdog thread so
    /// that the bug fails the test instead of hanging it.
    #[test]
    fn a_panic_on_a_replay_thread_reaches_the_caller() {
        let (sender, receiver) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let (world, eps) = episodes(2);
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(2)
                .build()
                .unwrap();
            let mut stream = eps.iter().cloned().map(Ok::<_, ()>);
            let replayed = std::panic::catch_unwind(AssertUnwindSafe(|| {
                replay_stream(
                    &world,
                    &mut stream,
                    &pool,
                    4,
                    &|| panic!("progress"),
                    &mut |_, _| {},
                )
            }));
            sender.send(replayed.is_err()).unwrap();
        });
        let panicked = receiver
            .recv_timeout(std::time::Duration::from_secs(120))
            .expect("replay_stream returned (it deadlocked otherwise)");
        assert!(panicked, "the panic reached the caller");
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
        let mut handed_back = 0;
        let result = replay_stream(&world, &mut stream, &pool, 2, &|| {}, &mut |_, _| {
            handed_back += 1;
        });
        assert_eq!(result, Err("cut"));
        assert_eq!(handed_back, 3, "the episodes before the error are replayed");
    }
}
