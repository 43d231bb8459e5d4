//! The interaction network (IN), deep sets (DS) and the sum-pooling ablation: parameter counts
//! worked out by hand, finite-difference checks of every network's backward pass (RN and GN
//! too, as the control), permutation symmetry, and the critic fitting a fixed batch.
#![allow(clippy::needless_range_loop)]

use super::tests::{check_permutation_symmetry_with, check_relabelling_changes_q};
use super::*;
use crate::learn::nn::Layout;
use crate::sim::rng::Rng;

/// Parameters of a Linear(i, o) with bias.
pub(super) fn lin(i: usize, o: usize) -> usize {
    i * o + o
}

/// Linear(i, 256) - ReLU - Linear(256, o).
pub(super) fn mlp2(i: usize, o: usize) -> usize {
    lin(i, HIDDEN) + lin(HIDDEN, o)
}

/// One-head attention of width h: q, k, v and the output Linear.
pub(super) fn att(h: usize) -> usize {
    4 * lin(h, h)
}

/// Actor readout: Linear(h, 256) - ReLU, then mean and log-std Linear(256, 4).
pub(super) fn actor_head(h: usize) -> usize {
    lin(h, HIDDEN) + 2 * lin(HIDDEN, DIM_ACT)
}

/// Q head: Linear(h, 256) - ReLU - Linear(256, 1).
pub(super) fn q_head(h: usize) -> usize {
    lin(h, HIDDEN) + lin(HIDDEN, 1)
}

/// (actor, critic) parameter counts of `arch` by hand, for 5 blocks; `sum` drops attention.
fn by_hand(arch: Arch, sum: bool) -> (usize, usize) {
    let a = |h: usize| if sum { 0 } else { att(h) };
    match arch {
        Arch::Gn | Arch::In => {
            // GN edge input [body 10, (act 4), edge goal 2, pos_i 3, pos_j 3]; IN [goal 2,
            // pos_i 3, pos_j 3] in both. Edge output 3 x the actor's edge input.
            let (ein_a, ein_c) = if arch == Arch::Gn { (18, 22) } else { (8, 8) };
            let eout = 3 * ein_a; // GN 54, IN 24
            let (nin_a, nin_c) = (10 + 15 + eout, 4 + 10 + 15 + eout); // GN 79 / 83, IN 49 / 53
            let actor = mlp2(ein_a, eout)
                + a(eout)
                + mlp2(nin_a, 2 * nin_a)
                + a(2 * nin_a)
                + actor_head(2 * nin_a);
            let critic = mlp2(ein_c, eout)
                + a(eout)
                + 2 * mlp2(nin_c, 2 * nin_c)
                + a(2 * nin_c)
                + 2 * q_head(2 * nin_c);
            (actor, critic)
        }
        Arch::Rn => (
            mlp2(18, 54) + a(54) + actor_head(54),
            mlp2(22, 54) + a(54) + 2 * q_head(54),
        ),
        Arch::Ds => {
            // Node input [body 10, obj 15, 12 goal entries]; the critic's has the action too.
            let (nin_a, nin_c) = (10 + 15 + 12, 4 + 10 + 15 + 12); // 37 / 41
            (
                mlp2(nin_a, 2 * nin_a) + a(2 * nin_a) + actor_head(2 * nin_a),
                2 * mlp2(nin_c, 2 * nin_c) + a(2 * nin_c) + 2 * q_head(2 * nin_c),
            )
        }
        Arch::Flat => unreachable!(),
    }
}

#[test]
fn in_and_ds_parameter_counts_match_the_layout_by_hand() {
    let d = Dims::default();
    let counts =
        |a: Arch, p: Pooling| AnySac::with_pooling(a, d, p, SacConfig::default(), 0).param_counts();
    // The written-out sums, for the record (5 blocks):
    // IN actor: mp 8*256+256 + 256*24+24 = 8,472; edge_att 4*(24*24+24) = 2,400;
    //   phi 49*256+256 + 256*98+98 = 37,986; node_att 4*(98*98+98) = 38,808;
    //   rho 98*256+256 + 2*(256*4+4) = 27,400; total 115,066.
    // IN critic: mp 8,472; edge_att 2,400; 2 phi 2*(53*256+256 + 256*106+106) = 82,132;
    //   node_att 4*(106*106+106) = 45,368; 2 rho 2*(106*256+256 + 256+1) = 55,298;
    //   total 193,670.
    // DS actor: phi 37*256+256 + 256*74+74 = 28,746; node_att 4*(74*74+74) = 22,200;
    //   rho 74*256+256 + 2*(256*4+4) = 21,256; total 72,202.
    // DS critic: 2 phi 2*(41*256+256 + 256*82+82) = 63,652; node_att 4*(82*82+82) = 27,224;
    //   2 rho 2*(82*256+256 + 256+1) = 43,010; total 133,886.
    assert_eq!(by_hand(Arch::In, false), (115_066, 193_670));
    assert_eq!(by_hand(Arch::Ds, false), (72_202, 133_886));
    // The hand formula reproduces the peer's GN and RN counts.
    assert_eq!(by_hand(Arch::Gn, false), (234_956, 356_884));
    assert_eq!(by_hand(Arch::Rn, false), (46_758, 60_320));
    for arch in [Arch::Rn, Arch::Gn, Arch::In, Arch::Ds] {
        for (pooling, sum) in [(Pooling::Attention, false), (Pooling::Sum, true)] {
            let got = counts(arch, pooling);
            println!(
                "{} ({}): actor {}, critic {}",
                arch.name(),
                pooling.name(),
                got.0,
                got.1
            );
            assert_eq!(got, by_hand(arch, sum), "{arch:?} {pooling:?}");
        }
    }
    // Flat has no sets: the pooling does not change it.
    assert_eq!(
        counts(Arch::Flat, Pooling::Sum),
        counts(Arch::Flat, Pooling::Attention)
    );
}

#[test]
fn arch_names_parse_back() {
    for arch in Arch::ALL {
        assert_eq!(arch.name().parse::<Arch>(), Ok(arch));
        assert_eq!(
            AnySac::new(arch, Dims::default(), SacConfig::default(), 0).arch(),
            arch
        );
    }
    assert_eq!("IN".parse::<Arch>(), Ok(Arch::In));
    assert_eq!("ds".parse::<Arch>(), Ok(Arch::Ds));
    assert!("resnet".parse::<Arch>().is_err());
    assert_eq!("sum".parse::<Pooling>(), Ok(Pooling::Sum));
}

/// ||fd - an|| / max(||fd||, ||an||, floor).
fn rel_l2(pairs: &[(f64, f64)], floor: f64) -> f64 {
    let norm =
        |f: &dyn Fn(&(f64, f64)) -> f64| pairs.iter().map(|p| f(p).powi(2)).sum::<f64>().sqrt();
    norm(&|p| p.0 - p.1) / norm(&|p| p.0).max(norm(&|p| p.1)).max(floor)
}

/// Central differences of `loss` (f32 networks, the loss accumulated in f64) against the
/// analytic gradient, per tensor at its 3 largest-gradient coordinates and 3 random ones.
/// Perturbing one coordinate moves few pre-activations, so ReLU kinks are seldom crossed;
/// still, in f32 a single coordinate can be off by several percent (rounding of the loss, a
/// crossed kink), so the error is taken per tensor: [`rel_l2`] over its 6 coordinates, floored
/// at 1e-2 of the network's largest |gradient|. Returns the worst tensor's.
pub(super) fn fd_coordinates(
    label: &str,
    layout: &Layout,
    p0: &[f32],
    grad: &[f32],
    rng: &mut Rng,
    mut loss: impl FnMut(&[f32]) -> f64,
) -> f64 {
    let h = FD_STEP;
    let scale = grad.iter().fold(0.0f64, |m, &g| m.max(g.abs() as f64));
    let mut p = p0.to_vec();
    let mut worst = (0.0f64, String::new());
    for info in &layout.params {
        let r = info.range();
        let mut idx: Vec<usize> = r.clone().collect();
        idx.sort_by(|&a, &b| grad[b].abs().total_cmp(&grad[a].abs()));
        let mut pick: Vec<usize> = idx.iter().take(3).copied().collect();
        for _ in 0..3 {
            pick.push(r.start + rng.index(info.len()));
        }
        let mut pairs = Vec::new();
        for i in pick {
            p[i] = p0[i] + h;
            let lp = loss(&p);
            p[i] = p0[i] - h;
            let lm = loss(&p);
            // The step actually taken, in f32.
            let step = (p0[i] + h) as f64 - (p0[i] - h) as f64;
            p[i] = p0[i];
            let (fd, an) = ((lp - lm) / step, grad[i] as f64);
            if std::env::var("FD_VERBOSE").is_ok() {
                eprintln!(
                    "{label} {}[{}]: fd {fd:.6e} analytic {an:.6e}",
                    info.name,
                    i - r.start
                );
            }
            pairs.push((fd, an));
        }
        let e = rel_l2(&pairs, 1e-2 * scale);
        if e > worst.0 {
            worst = (e, info.name.clone());
        }
    }
    println!("{label}: worst fd error {:.1e} ({})", worst.0, worst.1);
    worst.0
}

/// Finite-difference step (on parameters and actions).
pub(super) const FD_STEP: f32 = 1e-3;

/// Tolerance of the f32 finite-difference checks (per tensor, relative): a wrong backward pass
/// gives errors of order 1.
pub(super) const FD_TOL: f64 = 1e-1;

/// A tiny batch: 3 samples of `random_batch` (goals +-1, so g - ag in {-2, 0, 2}).
fn tiny(d: Dims, rng: &mut Rng) -> OwnedBatch {
    random_batch(d, 3, rng)
}

/// The random stream, the tiny batch and the initial parameters of a finite-difference check
/// of a network built from `d` with `layout`.
fn fd_setup(d: Dims, layout: &Layout, seed: u64) -> (Rng, OwnedBatch, Vec<f32>) {
    let mut rng = Rng::new(seed);
    let b = tiny(d, &mut rng);
    let p0 = layout.init::<f32>(&mut Rng::new(seed + 1));
    (rng, b, p0)
}

/// The batch's observations and goals as network input.
fn goal_obs(b: &OwnedBatch) -> GoalObs<'_> {
    GoalObs {
        obs: &b.obs,
        ag: &b.ag,
        g: &b.g,
        batch: b.batch,
    }
}

/// `critic`: the critic's parameters, which IN's shared actor reads (held fixed here).
pub(super) fn fd_check_actor<A: Actor>(label: &str, actor: A, critic: &[f32], seed: u64) -> f64 {
    let (mut rng, b, p0) = fd_setup(actor.dims(), actor.layout(), seed);
    let (n, x) = (b.batch, goal_obs(&b));
    // Loss = sum(wm * mean + ws * log_std).
    let wm: Vec<f32> = (0..n * DIM_ACT).map(|_| rng.normal_f32()).collect();
    let ws: Vec<f32> = (0..n * DIM_ACT).map(|_| rng.normal_f32()).collect();
    let mut tape = A::Tape::default();
    let loss = |p: &[f32], tape: &mut A::Tape| {
        actor.forward(p, critic, &x, tape);
        let (m, s) = actor.head(tape, n);
        (0..n * DIM_ACT)
            .map(|i| wm[i] as f64 * m[i] as f64 + ws[i] as f64 * s[i] as f64)
            .sum::<f64>()
    };
    loss(&p0, &mut tape);
    let mut grad = vec![0.0f32; p0.len()];
    actor.backward(&p0, &mut grad, n, &mut tape, &wm, &ws);
    let mut t2 = A::Tape::default();
    fd_coordinates(
        &format!("{label} actor"),
        actor.layout(),
        &p0,
        &grad,
        &mut rng,
        |p| loss(p, &mut t2),
    )
}

/// Returns the worst parameter-gradient error and the worst action-gradient error.
pub(super) fn fd_check_critic<C: Critic>(label: &str, critic: C, seed: u64) -> (f64, f64) {
    let (mut rng, b, p0) = fd_setup(critic.dims(), critic.layout(), seed);
    let (n, x) = (b.batch, goal_obs(&b));
    let w1: Vec<f32> = (0..n).map(|_| rng.normal_f32()).collect();
    let w2: Vec<f32> = (0..n).map(|_| rng.normal_f32()).collect();
    // Loss = sum(w1 q1 + w2 q2).
    let loss = |p: &[f32], act: &[f32], tape: &mut C::Tape| {
        critic.forward(p, &x, act, tape);
        let (q1, q2) = critic.q(tape, n);
        (0..n)
            .map(|i| w1[i] as f64 * q1[i] as f64 + w2[i] as f64 * q2[i] as f64)
            .sum::<f64>()
    };
    let mut tape = C::Tape::default();
    loss(&p0, &b.actions, &mut tape);
    let mut grad = vec![0.0f32; p0.len()];
    let mut d_act = vec![0.0f32; n * DIM_ACT];
    critic.backward(
        &p0,
        Some(&mut grad),
        n,
        &mut tape,
        &w1,
        &w2,
        Some(&mut d_act),
    );
    // Without parameter gradients the action gradient is the same.
    let mut d_act2 = vec![0.0f32; n * DIM_ACT];
    loss(&p0, &b.actions, &mut tape);
    critic.backward(&p0, None, n, &mut tape, &w1, &w2, Some(&mut d_act2));
    assert_eq!(
        d_act, d_act2,
        "{label}: action gradient with and without grad"
    );
    let mut t2 = C::Tape::default();
    let e = fd_coordinates(
        &format!("{label} critic"),
        critic.layout(),
        &p0,
        &grad,
        &mut rng,
        |p| loss(p, &b.actions, &mut t2),
    );
    // dL/d(action), coordinate by coordinate.
    let h = FD_STEP;
    let mut act = b.actions.clone();
    let scale = d_act.iter().fold(0.0f64, |m, &v| m.max(v.abs() as f64));
    let mut pairs = Vec::new();
    for i in 0..n * DIM_ACT {
        act[i] = b.actions[i] + h;
        let lp = loss(&p0, &act, &mut t2);
        act[i] = b.actions[i] - h;
        let lm = loss(&p0, &act, &mut t2);
        act[i] = b.actions[i];
        let step = (b.actions[i] + h) as f64 - (b.actions[i] - h) as f64;
        let (fd, an) = ((lp - lm) / step, d_act[i] as f64);
        if std::env::var("FD_VERBOSE").is_ok() {
            eprintln!("{label} d_act[{i}]: fd {fd:.6e} analytic {an:.6e}");
        }
        pairs.push((fd, an));
    }
    let ea = rel_l2(&pairs, 1e-2 * scale);
    println!("{label} critic: action gradient worst fd error {ea:.1e}");
    (e, ea)
}

pub(super) fn check_backward<A: Actor, C: Critic>(label: &str, actor: A, critic: C) {
    let critic_params = critic.layout().init::<f32>(&mut Rng::new(41));
    let ea = fd_check_actor(label, actor, &critic_params, 31);
    let (ec, eact) = fd_check_critic(label, critic, 37);
    assert!(
        ea < FD_TOL && ec < FD_TOL && eact < FD_TOL,
        "{label}: actor {ea:.1e}, critic {ec:.1e}, action {eact:.1e}"
    );
}

#[test]
fn rn_and_gn_backward_matches_finite_differences() {
    // The control: these two also match PyTorch's gradients.
    let d = Dims::default();
    check_backward("rn", RnActor::new(d), RnCritic::new(d));
    check_backward("gn", GnActor::new(d), GnCritic::new(d));
}

#[test]
fn in_backward_matches_finite_differences() {
    let d = Dims::default();
    check_backward("in", GnActor::interaction(d), GnCritic::interaction(d));
}

#[test]
fn ds_backward_matches_finite_differences() {
    let d = Dims::default();
    check_backward("ds", DsActor::new(d), DsCritic::new(d));
}

#[test]
fn sum_pooling_backward_matches_finite_differences() {
    let (d, s) = (Dims::default(), Pooling::Sum);
    check_backward(
        "rn sum",
        RnActor::with_pooling(d, s),
        RnCritic::with_pooling(d, s),
    );
    check_backward(
        "gn sum",
        GnActor::with_options(d, true, s),
        GnCritic::with_options(d, true, s),
    );
    check_backward(
        "in sum",
        GnActor::with_options(d, false, s),
        GnCritic::with_options(d, false, s),
    );
    check_backward(
        "ds sum",
        DsActor::with_pooling(d, s),
        DsCritic::with_pooling(d, s),
    );
}

#[test]
fn in_is_invariant_to_relabelling_blocks() {
    check_permutation_symmetry_with(Arch::In, Pooling::Attention, false);
}

#[test]
fn ds_is_invariant_to_relabelling_blocks_when_g_equals_ag() {
    // With g = ag every node's goal entries are zero: the node set is relabelling-invariant.
    check_permutation_symmetry_with(Arch::Ds, Pooling::Attention, true);
}

#[test]
fn ds_goal_entries_follow_the_block_labels() {
    // With g != ag, block i's goal entries (ascending goal index) are ordered by the other
    // blocks' labels, so relabelling changes DS's output, as it changes Flat's.
    check_relabelling_changes_q(Arch::Ds);
}

#[test]
fn sum_pooling_keeps_the_graph_networks_invariant() {
    for arch in [Arch::Rn, Arch::Gn, Arch::In] {
        check_permutation_symmetry_with(arch, Pooling::Sum, false);
    }
    check_permutation_symmetry_with(Arch::Ds, Pooling::Sum, true);
}

#[test]
fn sum_pooled_updates_on_one_batch_fit_the_critic() {
    let d = Dims::default();
    for arch in [Arch::Rn, Arch::Gn, Arch::In, Arch::Ds] {
        let mut rng = Rng::new(21);
        let b = random_batch(d, 32, &mut rng);
        let eps: Vec<f32> = (0..32 * DIM_ACT).map(|_| rng.normal_f32()).collect();
        let mut sac = AnySac::with_pooling(arch, d, Pooling::Sum, SacConfig::default(), 2);
        let first = sac.update(&b.view(), &eps, &eps);
        let mut last = first;
        for _ in 0..40 {
            last = sac.update(&b.view(), &eps, &eps);
        }
        assert!(last.critic_loss.is_finite() && last.policy_loss.is_finite());
        assert!(
            last.critic_loss < 0.5 * first.critic_loss,
            "{arch:?} sum: critic loss {} -> {}",
            first.critic_loss,
            last.critic_loss
        );
    }
}
