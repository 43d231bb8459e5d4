//! How training processes agree: the operations the loop calls to combine what every process's
//! workers produced. One process needs none of them ([`SingleProcess`]); the `mpi` feature
//! provides them over MPI (`learn::train::mpi`), and [`ThreadRanks`] over channels between
//! threads of one process, so that the same loop runs as several ranks in the tests of the
//! default build.
//!
//! The easy-to-get-wrong part is the sums. Floating-point addition is not associative, so a
//! sum over processes (gradients, normaliser statistics) must be taken in the order a single
//! process would take it over the same workers: worker 0, 1, 2, ... of the whole run, never
//! the MPI library's reduction tree. [`Collective::ordered_fold_f32`] does that as a chain:
//! rank r receives the running sum of ranks 0..r, adds its own workers in order, and passes
//! it on; the last rank's result is broadcast. `mpirun -n P` with W workers each therefore
//! gives the bytes of one process with P x W workers.

use std::ops::Range;

/// The collective operations of the training loop. Every call is made by every rank, in the
/// same order (MPI's rule for collectives).
pub trait Collective {
    /// This process's rank, 0..size.
    fn rank(&self) -> usize;
    /// Number of processes.
    fn size(&self) -> usize;
    /// Folds every rank's contribution into `acc`, in rank order, and gives every rank the
    /// result. Rank 0 starts from `acc` as passed; rank r > 0 receives rank r - 1's result
    /// into it. `fold(offset, piece)` adds this rank's contribution to
    /// `acc[offset..offset + piece.len()]`; it is called on consecutive pieces of at most
    /// `piece_len` values (at least once, in order), so that rank r + 1 adds to the first
    /// piece while rank r works on the second.
    fn ordered_fold_f32(
        &mut self,
        acc: &mut [f32],
        piece_len: usize,
        fold: &mut dyn FnMut(usize, &mut [f32]),
    );
    /// As [`Collective::ordered_fold_f32`] for f64, in one piece.
    fn ordered_fold_f64(&mut self, acc: &mut [f64], fold: &mut dyn FnMut(&mut [f64]));
    /// Every rank's `local`, concatenated in rank order, on every rank.
    fn all_gather_f32(&mut self, local: &[f32]) -> Vec<f32>;
    /// Every rank's `local` on rank 0, in rank order (`None` on the other ranks).
    fn gather_bytes(&mut self, local: Vec<u8>) -> Option<Vec<Vec<u8>>>;
    /// Rank 0's `bytes` on every rank.
    fn broadcast_bytes(&mut self, bytes: &mut Vec<u8>);
    /// A message of its own for every rank, made by rank 0 one at a time (`part(r)` for rank
    /// r, sent and dropped before the next is made); rank 0 passes `Some(part)`, the others
    /// `None`. Returns this rank's.
    fn scatter_bytes(&mut self, part: Option<&mut dyn FnMut(usize) -> Vec<u8>>) -> Vec<u8>;
    /// The MPI library's version string; empty without MPI.
    fn library_version(&self) -> String {
        String::new()
    }
    /// What this rank has sent and how long it spent in these calls (waiting included).
    fn traffic(&self) -> Traffic {
        Traffic::default()
    }
}

/// Bytes a rank sent and wall seconds it spent in collective calls.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Traffic {
    pub bytes_sent: u64,
    pub secs: f64,
}

/// A single training process: every operation is the identity.
#[derive(Clone, Copy, Debug, Default)]
pub struct SingleProcess;

impl Collective for SingleProcess {
    fn rank(&self) -> usize {
        0
    }
    fn size(&self) -> usize {
        1
    }
    fn ordered_fold_f32(
        &mut self,
        acc: &mut [f32],
        piece_len: usize,
        fold: &mut dyn FnMut(usize, &mut [f32]),
    ) {
        for range in pieces(acc.len(), piece_len) {
            fold(range.start, &mut acc[range]);
        }
    }
    fn ordered_fold_f64(&mut self, acc: &mut [f64], fold: &mut dyn FnMut(&mut [f64])) {
        fold(acc);
    }
    fn all_gather_f32(&mut self, local: &[f32]) -> Vec<f32> {
        local.to_vec()
    }
    fn gather_bytes(&mut self, local: Vec<u8>) -> Option<Vec<Vec<u8>>> {
        Some(vec![local])
    }
    fn broadcast_bytes(&mut self, _bytes: &mut Vec<u8>) {}
    fn scatter_bytes(&mut self, part: Option<&mut dyn FnMut(usize) -> Vec<u8>>) -> Vec<u8> {
        part.map(|make| make(0)).unwrap_or_default()
    }
}

/// The pieces `ordered_fold_f32` cuts `len` values into: consecutive ranges of at most
/// `piece_len`, at least one (empty when `len` is 0).
pub fn pieces(len: usize, piece_len: usize) -> Vec<Range<usize>> {
    let step = piece_len.max(1);
    let mut out: Vec<Range<usize>> = (0..len)
        .step_by(step)
        .map(|s| s..(s + step).min(len))
        .collect();
    if out.is_empty() {
        out.push(0..0);
    }
    out
}

/// The point-to-point transport a chain of ranks needs; [`Collective`] follows from it for
/// every implementation ([`ThreadRanks`] here, MPI behind the `mpi` feature).
pub trait Transport {
    fn this_rank(&self) -> usize;
    fn n_ranks(&self) -> usize;
    fn send_f32(&mut self, to: usize, data: &[f32]);
    fn recv_f32(&mut self, from: usize, into: &mut [f32]);
    fn send_f64(&mut self, to: usize, data: &[f64]);
    fn recv_f64(&mut self, from: usize, into: &mut [f64]);
    fn send_bytes(&mut self, to: usize, data: &[u8]);
    fn recv_bytes(&mut self, from: usize) -> Vec<u8>;
    /// `root`'s `buf` on every rank (the same length everywhere).
    fn broadcast_f32(&mut self, root: usize, buf: &mut [f32]);
    fn broadcast_f64(&mut self, root: usize, buf: &mut [f64]);
    /// Rank 0's `bytes` on every rank (any length).
    fn broadcast_bytes_from_0(&mut self, bytes: &mut Vec<u8>);
}

/// The chain fold over a transport: receive from the rank before, fold, send to the rank
/// after, piece by piece; then the last rank's result to every rank.
pub fn chain_fold_f32<T: Transport + ?Sized>(
    t: &mut T,
    acc: &mut [f32],
    piece_len: usize,
    fold: &mut dyn FnMut(usize, &mut [f32]),
) {
    let (rank, size) = (t.this_rank(), t.n_ranks());
    for range in pieces(acc.len(), piece_len) {
        let piece = &mut acc[range.clone()];
        if rank > 0 {
            t.recv_f32(rank - 1, piece);
        }
        fold(range.start, piece);
        if rank + 1 < size {
            t.send_f32(rank + 1, piece);
        }
    }
    // The result, from the last rank to every other (a broadcast adds nothing).
    if size > 1 {
        t.broadcast_f32(size - 1, acc);
    }
}

/// [`chain_fold_f32`] for f64, in one piece.
pub fn chain_fold_f64<T: Transport + ?Sized>(
    t: &mut T,
    acc: &mut [f64],
    fold: &mut dyn FnMut(&mut [f64]),
) {
    let (rank, size) = (t.this_rank(), t.n_ranks());
    if rank > 0 {
        t.recv_f64(rank - 1, acc);
    }
    fold(acc);
    if rank + 1 < size {
        t.send_f64(rank + 1, acc);
    }
    if size > 1 {
        t.broadcast_f64(size - 1, acc);
    }
}

/// Every rank's bytes on rank 0, in rank order.
pub fn gather_bytes_to_root<T: Transport + ?Sized>(
    t: &mut T,
    local: Vec<u8>,
) -> Option<Vec<Vec<u8>>> {
    if t.this_rank() == 0 {
        let mut all = vec![local];
        for from in 1..t.n_ranks() {
            all.push(t.recv_bytes(from));
        }
        Some(all)
    } else {
        t.send_bytes(0, &local);
        None
    }
}

/// Rank 0's bytes on every rank.
pub fn broadcast_bytes_from_root<T: Transport + ?Sized>(t: &mut T, bytes: &mut Vec<u8>) {
    if t.n_ranks() > 1 {
        t.broadcast_bytes_from_0(bytes);
    }
}

/// Rank 0's messages, one to each rank, made one at a time.
pub fn scatter_bytes_from_root<T: Transport + ?Sized>(
    t: &mut T,
    part: Option<&mut dyn FnMut(usize) -> Vec<u8>>,
) -> Vec<u8> {
    match part {
        Some(make) => {
            for to in 1..t.n_ranks() {
                let bytes = make(to);
                t.send_bytes(to, &bytes);
            }
            make(0)
        }
        None => t.recv_bytes(0),
    }
}

/// Every rank's f32 values on every rank, in rank order.
pub fn all_gather_f32_over<T: Transport + ?Sized>(t: &mut T, local: &[f32]) -> Vec<f32> {
    let mut bytes = match gather_bytes_to_root(t, f32s_to_bytes(local)) {
        Some(all) => all.concat(),
        None => Vec::new(),
    };
    broadcast_bytes_from_root(t, &mut bytes);
    bytes_to_f32s(&bytes)
}

fn f32s_to_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn bytes_to_f32s(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// Ranks as threads of one process, connected by channels: the collective operations with
/// the data paths of several processes, for tests in the default build (and a model of what
/// the MPI implementation must do).
pub struct ThreadRanks {
    rank: usize,
    size: usize,
    /// `to[r]`: the channel to rank r.
    to: Vec<std::sync::mpsc::Sender<Message>>,
    /// `from[r]`: the channel from rank r.
    from: Vec<std::sync::mpsc::Receiver<Message>>,
    traffic: Traffic,
}

enum Message {
    F32(Vec<f32>),
    F64(Vec<f64>),
    Bytes(Vec<u8>),
}

impl ThreadRanks {
    /// `size` connected ranks, rank r at index r; hand each to its own thread.
    pub fn connected(size: usize) -> Vec<ThreadRanks> {
        assert!(size >= 1, "at least one rank");
        // channels[i][j]: from rank i to rank j.
        let mut senders: Vec<Vec<Option<std::sync::mpsc::Sender<Message>>>> = (0..size)
            .map(|_| (0..size).map(|_| None).collect())
            .collect();
        let mut receivers: Vec<Vec<Option<std::sync::mpsc::Receiver<Message>>>> = (0..size)
            .map(|_| (0..size).map(|_| None).collect())
            .collect();
        for (i, row) in senders.iter_mut().enumerate() {
            for (j, slot) in row.iter_mut().enumerate() {
                let (s, r) = std::sync::mpsc::channel();
                *slot = Some(s);
                receivers[j][i] = Some(r);
            }
        }
        senders
            .into_iter()
            .zip(receivers)
            .enumerate()
            .map(|(rank, (to, from))| ThreadRanks {
                rank,
                size,
                to: to.into_iter().map(|s| s.expect("made")).collect(),
                from: from.into_iter().map(|r| r.expect("made")).collect(),
                traffic: Traffic::default(),
            })
            .collect()
    }

    fn send(&mut self, to: usize, m: Message, bytes: usize) {
        self.traffic.bytes_sent += bytes as u64;
        self.to[to]
            .send(m)
            .unwrap_or_else(|_| panic!("rank {to} has stopped"));
    }

    fn recv(&mut self, from: usize) -> Message {
        self.from[from]
            .recv()
            .unwrap_or_else(|_| panic!("rank {from} has stopped"))
    }
}

impl Transport for ThreadRanks {
    fn this_rank(&self) -> usize {
        self.rank
    }
    fn n_ranks(&self) -> usize {
        self.size
    }
    fn send_f32(&mut self, to: usize, data: &[f32]) {
        self.send(to, Message::F32(data.to_vec()), 4 * data.len());
    }
    fn recv_f32(&mut self, from: usize, into: &mut [f32]) {
        match self.recv(from) {
            Message::F32(v) if v.len() == into.len() => into.copy_from_slice(&v),
            _ => panic!("rank {from} sent something else than {} f32", into.len()),
        }
    }
    fn send_f64(&mut self, to: usize, data: &[f64]) {
        self.send(to, Message::F64(data.to_vec()), 8 * data.len());
    }
    fn recv_f64(&mut self, from: usize, into: &mut [f64]) {
        match self.recv(from) {
            Message::F64(v) if v.len() == into.len() => into.copy_from_slice(&v),
            _ => panic!("rank {from} sent something else than {} f64", into.len()),
        }
    }
    fn send_bytes(&mut self, to: usize, data: &[u8]) {
        self.send(to, Message::Bytes(data.to_vec()), data.len());
    }
    fn recv_bytes(&mut self, from: usize) -> Vec<u8> {
        match self.recv(from) {
            Message::Bytes(v) => v,
            _ => panic!("rank {from} sent something else than bytes"),
        }
    }
    fn broadcast_f32(&mut self, root: usize, buf: &mut [f32]) {
        if self.rank == root {
            for to in (0..self.size).filter(|&r| r != root) {
                self.send_f32(to, buf);
            }
        } else {
            self.recv_f32(root, buf);
        }
    }
    fn broadcast_f64(&mut self, root: usize, buf: &mut [f64]) {
        if self.rank == root {
            for to in (0..self.size).filter(|&r| r != root) {
                self.send_f64(to, buf);
            }
        } else {
            self.recv_f64(root, buf);
        }
    }
    fn broadcast_bytes_from_0(&mut self, bytes: &mut Vec<u8>) {
        if self.rank == 0 {
            for to in 1..self.size {
                self.send_bytes(to, bytes);
            }
        } else {
            *bytes = self.recv_bytes(0);
        }
    }
}

/// [`Collective`] for any [`Transport`], by the chain functions above.
macro_rules! collective_over_transport {
    ($t:ty) => {
        impl $crate::learn::train::collective::Collective for $t {
            fn rank(&self) -> usize {
                $crate::learn::train::collective::Transport::this_rank(self)
            }
            fn size(&self) -> usize {
                $crate::learn::train::collective::Transport::n_ranks(self)
            }
            fn ordered_fold_f32(
                &mut self,
                acc: &mut [f32],
                piece_len: usize,
                fold: &mut dyn FnMut(usize, &mut [f32]),
            ) {
                let t0 = std::time::Instant::now();
                $crate::learn::train::collective::chain_fold_f32(self, acc, piece_len, fold);
                self.add_secs(t0.elapsed().as_secs_f64());
            }
            fn ordered_fold_f64(&mut self, acc: &mut [f64], fold: &mut dyn FnMut(&mut [f64])) {
                let t0 = std::time::Instant::now();
                $crate::learn::train::collective::chain_fold_f64(self, acc, fold);
                self.add_secs(t0.elapsed().as_secs_f64());
            }
            fn all_gather_f32(&mut self, local: &[f32]) -> Vec<f32> {
                let t0 = std::time::Instant::now();
                let out = $crate::learn::train::collective::all_gather_f32_over(self, local);
                self.add_secs(t0.elapsed().as_secs_f64());
                out
            }
            fn gather_bytes(&mut self, local: Vec<u8>) -> Option<Vec<Vec<u8>>> {
                let t0 = std::time::Instant::now();
                let out = $crate::learn::train::collective::gather_bytes_to_root(self, local);
                self.add_secs(t0.elapsed().as_secs_f64());
                out
            }
            fn broadcast_bytes(&mut self, bytes: &mut Vec<u8>) {
                let t0 = std::time::Instant::now();
                $crate::learn::train::collective::broadcast_bytes_from_root(self, bytes);
                self.add_secs(t0.elapsed().as_secs_f64());
            }
            fn scatter_bytes(&mut self, part: Option<&mut dyn FnMut(usize) -> Vec<u8>>) -> Vec<u8> {
                let t0 = std::time::Instant::now();
                let out = $crate::learn::train::collective::scatter_bytes_from_root(self, part);
                self.add_secs(t0.elapsed().as_secs_f64());
                out
            }
            fn library_version(&self) -> String {
                self.library()
            }
            fn traffic(&self) -> $crate::learn::train::collective::Traffic {
                self.traffic_so_far()
            }
        }
    };
}
#[cfg_attr(not(feature = "mpi"), allow(unused_imports))] // the `mpi` feature's transport
pub(crate) use collective_over_transport;

impl ThreadRanks {
    fn add_secs(&mut self, secs: f64) {
        self.traffic.secs += secs;
    }
    fn library(&self) -> String {
        String::new()
    }
    fn traffic_so_far(&self) -> Traffic {
        self.traffic
    }
}

collective_over_transport!(ThreadRanks);

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `f` on `size` thread ranks and returns their results in rank order.
    fn on_ranks<R: Send>(size: usize, f: impl Fn(&mut ThreadRanks) -> R + Sync) -> Vec<R> {
        let ranks = ThreadRanks::connected(size);
        std::thread::scope(|s| {
            let f = &f;
            let handles: Vec<_> = ranks
                .into_iter()
                .map(|mut r| s.spawn(move || f(&mut r)))
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        })
    }

    #[test]
    fn the_chain_sum_adds_in_worker_order_whatever_the_split() {
        // Values whose sum depends on the order: 1e8 + 1 + ... in f32.
        let workers: Vec<Vec<f32>> = (0..6)
            .map(|w| {
                (0..7)
                    .map(|i| 1e8f32.powi((w + i) % 2) * (1.0 + w as f32))
                    .collect()
            })
            .collect();
        let serial: Vec<f32> = (0..7)
            .map(|i| workers.iter().map(|v| v[i]).fold(-0.0, |a, b| a + b))
            .collect();
        for size in [1, 2, 3, 6] {
            let per = 6 / size;
            let results = on_ranks(size, |t| {
                let mut acc = vec![-0.0f32; 7];
                let mine = &workers[t.rank() * per..(t.rank() + 1) * per];
                t.ordered_fold_f32(&mut acc, 3, &mut |offset, piece| {
                    for w in mine {
                        for (a, &v) in piece.iter_mut().zip(&w[offset..]) {
                            *a += v;
                        }
                    }
                });
                acc
            });
            for r in results {
                assert_eq!(
                    r.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    serial.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    "{size} ranks"
                );
            }
        }
    }

    #[test]
    fn gathers_and_broadcasts_keep_rank_order() {
        let results = on_ranks(3, |t| {
            let r = t.rank() as f32;
            let all = t.all_gather_f32(&vec![r; t.rank() + 1]);
            let gathered = t.gather_bytes(vec![t.rank() as u8; 2]);
            let mut b = if t.rank() == 0 {
                vec![9, 8]
            } else {
                Vec::new()
            };
            t.broadcast_bytes(&mut b);
            let mut part = |r: usize| vec![r as u8 * 10];
            let mine = if t.rank() == 0 {
                t.scatter_bytes(Some(&mut part))
            } else {
                t.scatter_bytes(None)
            };
            assert_eq!(mine, vec![t.rank() as u8 * 10]);
            (all, gathered, b, t.traffic().bytes_sent > 0)
        });
        for (rank, (all, gathered, b, sent)) in results.into_iter().enumerate() {
            assert_eq!(all, vec![0.0, 1.0, 1.0, 2.0, 2.0, 2.0]);
            assert_eq!(
                gathered,
                (rank == 0).then(|| vec![vec![0, 0], vec![1, 1], vec![2, 2]])
            );
            assert_eq!(b, vec![9, 8]);
            assert!(sent);
        }
        assert_eq!(pieces(0, 4), vec![0..0]);
        assert_eq!(pieces(5, 2), vec![0..2, 2..4, 4..5]);
    }
}
