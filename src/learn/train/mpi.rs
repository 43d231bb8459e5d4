//! [`Collective`](crate::learn::train::collective::Collective) over MPI (the `mpi` feature):
//! the chain sums, gathers and broadcasts of `collective` on `MPI_COMM_WORLD`, with blocking
//! point-to-point messages for the chain and `MPI_Bcast` for its result. Only the main thread
//! calls MPI (`MPI_THREAD_FUNNELED`); worker threads never do.
//!
//! No floating-point arithmetic happens inside MPI: every sum is the chain's, in the run's
//! worker order, so the bytes do not depend on the MPI library, its reduction algorithms or
//! the placement of ranks.

use mpi::traits::{Communicator, Destination, Root, Source};

use crate::learn::train::collective::{collective_over_transport, Traffic, Transport};

/// Largest message, in elements: MPI counts are 32-bit, so longer buffers go in parts.
const MAX_MESSAGE: usize = 1 << 28;

/// MPI initialised for training. Keep it alive for the whole run: dropping it finalises MPI.
pub struct MpiRuntime {
    universe: mpi::environment::Universe,
}

impl MpiRuntime {
    /// Initialises MPI; `None` if the library cannot (for example without a launcher it
    /// knows how to reach).
    pub fn initialize() -> Option<MpiRuntime> {
        let (universe, _level) = mpi::initialize_with_threading(mpi::Threading::Funneled)?;
        let runtime = MpiRuntime { universe };
        if runtime.size() > 1 {
            runtime.abort_on_panic();
        }
        Some(runtime)
    }

    /// A panic that reaches the main thread (a worker's is joined there) stops every rank:
    /// unwinding would finalise MPI on this rank while the others wait for it in a
    /// collective call, for ever. The panic's own message is printed first; exit code 101,
    /// Rust's for a panic.
    fn abort_on_panic(&self) {
        let (rank, size) = (self.rank(), self.size());
        let main = std::thread::current().id();
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            default(info);
            if std::thread::current().id() == main {
                eprintln!("autotelic (rank {rank} of {size}): panicked; stopping every rank");
                mpi::topology::SimpleCommunicator::world().abort(101);
            }
        }));
    }

    pub fn rank(&self) -> usize {
        self.universe.world().rank() as usize
    }

    pub fn size(&self) -> usize {
        self.universe.world().size() as usize
    }

    /// The operations of the training loop over this runtime's world.
    pub fn collective(&self) -> MpiCollective {
        MpiCollective {
            world: self.universe.world(),
            library: mpi::environment::library_version().unwrap_or_default(),
            traffic: Traffic::default(),
        }
    }

    /// Stops every rank of the job with `code` (`MPI_Abort`): what a rank does after an
    /// error, so that no other rank waits for it forever.
    pub fn abort(&self, code: i32) -> ! {
        self.universe.world().abort(code)
    }
}

/// The training loop's collective operations over `MPI_COMM_WORLD`.
pub struct MpiCollective {
    world: mpi::topology::SimpleCommunicator,
    library: String,
    traffic: Traffic,
}

impl MpiCollective {
    fn add_secs(&mut self, secs: f64) {
        self.traffic.secs += secs;
    }
    fn library(&self) -> String {
        self.library.clone()
    }
    fn traffic_so_far(&self) -> Traffic {
        self.traffic
    }
    fn sent(&mut self, bytes: usize) {
        self.traffic.bytes_sent += bytes as u64;
    }
}

impl Transport for MpiCollective {
    fn this_rank(&self) -> usize {
        self.world.rank() as usize
    }
    fn n_ranks(&self) -> usize {
        self.world.size() as usize
    }
    fn send_f32(&mut self, to: usize, data: &[f32]) {
        let p = self.world.process_at_rank(to as i32);
        for part in data.chunks(MAX_MESSAGE) {
            p.send(part);
        }
        self.sent(4 * data.len());
    }
    fn recv_f32(&mut self, from: usize, into: &mut [f32]) {
        let p = self.world.process_at_rank(from as i32);
        for part in into.chunks_mut(MAX_MESSAGE) {
            p.receive_into(part);
        }
    }
    fn send_f64(&mut self, to: usize, data: &[f64]) {
        let p = self.world.process_at_rank(to as i32);
        for part in data.chunks(MAX_MESSAGE) {
            p.send(part);
        }
        self.sent(8 * data.len());
    }
    fn recv_f64(&mut self, from: usize, into: &mut [f64]) {
        let p = self.world.process_at_rank(from as i32);
        for part in into.chunks_mut(MAX_MESSAGE) {
            p.receive_into(part);
        }
    }
    fn send_bytes(&mut self, to: usize, data: &[u8]) {
        let p = self.world.process_at_rank(to as i32);
        p.send(&(data.len() as u64));
        for part in data.chunks(MAX_MESSAGE) {
            p.send(part);
        }
        self.sent(8 + data.len());
    }
    fn recv_bytes(&mut self, from: usize) -> Vec<u8> {
        let p = self.world.process_at_rank(from as i32);
        let (len, _) = p.receive::<u64>();
        let mut out = vec![0u8; len as usize];
        for part in out.chunks_mut(MAX_MESSAGE) {
            p.receive_into(part);
        }
        out
    }
    fn broadcast_f32(&mut self, root: usize, buf: &mut [f32]) {
        let r = self.world.process_at_rank(root as i32);
        for part in buf.chunks_mut(MAX_MESSAGE) {
            r.broadcast_into(part);
        }
        if self.this_rank() == root {
            self.sent(4 * buf.len());
        }
    }
    fn broadcast_f64(&mut self, root: usize, buf: &mut [f64]) {
        let r = self.world.process_at_rank(root as i32);
        for part in buf.chunks_mut(MAX_MESSAGE) {
            r.broadcast_into(part);
        }
        if self.this_rank() == root {
            self.sent(8 * buf.len());
        }
    }
    fn broadcast_bytes_from_0(&mut self, bytes: &mut Vec<u8>) {
        let r = self.world.process_at_rank(0);
        let mut len = bytes.len() as u64;
        r.broadcast_into(&mut len);
        bytes.resize(len as usize, 0);
        for part in bytes.chunks_mut(MAX_MESSAGE) {
            r.broadcast_into(part);
        }
        if self.this_rank() == 0 {
            self.sent(8 + bytes.len());
        }
    }
}

collective_over_transport!(MpiCollective);
