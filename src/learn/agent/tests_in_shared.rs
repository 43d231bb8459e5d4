//! IN's shared wiring (`in_shared.rs`): the actor reads the critic's edge stage, computes IN's
//! actor on it, sends it no gradient; the critic's loss alone trains it; the target critic
//! reads the online one; finite differences, permutation symmetry and fitting a batch.
#![allow(clippy::needless_range_loop)]

use super::tests::check_permutation_symmetry_in;
use super::tests_in_ds::{check_backward, fd_coordinates, FD_STEP, FD_TOL};
use super::tests_options::shared;
use super::*;
use crate::learn::nn::{mse, mse_backward, tanh_gaussian_sample, Layout, SampleTape};
use crate::sim::rng::Rng;

/// The shared wiring's networks on `d`, in a SAC learner seeded `seed`.
fn shared_sac(d: Dims, seed: u64) -> Sac<InSharedActor, GnCritic> {
    let d = shared(d);
    Sac::new(
        InSharedActor::new(d),
        GnCritic::interaction(d),
        SacConfig::default(),
        seed,
    )
}

fn weight_names(l: &Layout) -> Vec<String> {
    l.params
        .iter()
        .map(|p| p.name.clone())
        .filter(|n| n.ends_with(".weight"))
        .collect()
}

/// The parameter names of `l` in `range`, in layout order.
fn names_in(l: &Layout, range: std::ops::Range<usize>) -> Vec<String> {
    l.params
        .iter()
        .filter(|p| p.range().start >= range.start && p.range().end <= range.end)
        .map(|p| p.name.clone())
        .collect()
}

#[test]
fn in_shared_parameter_names_are_readable() {
    for base in [Dims::default(), Dims::continuous(5)] {
        let d = shared(base);
        let (actor, critic) = (InSharedActor::new(d), GnCritic::interaction(d));
        let w = |s: &[&str]| -> Vec<String> { s.iter().map(|n| format!("{n}.weight")).collect() };
        // No edge stage of its own: the node stage and the readout.
        assert_eq!(
            weight_names(actor.layout()),
            w(&[
                "phi.l1",
                "phi.l2",
                "node_att.q",
                "node_att.k",
                "node_att.v",
                "node_att.dense",
                "rho.l1",
                "rho.mean",
                "rho.log_std"
            ])
        );
        // The critic is IN's, and the actor reads exactly its edge stage.
        let separate = GnCritic::interaction(base);
        assert_eq!(
            weight_names(critic.layout()),
            weight_names(separate.layout())
        );
        let read = actor.shared_critic_params();
        let edge_stage: Vec<String> = critic
            .layout()
            .params
            .iter()
            .map(|p| p.name.clone())
            .filter(|n| n.starts_with("mp.") || n.starts_with("edge_att."))
            .collect();
        assert_eq!(edge_stage.len(), 12);
        assert_eq!(names_in(critic.layout(), read.clone()), edge_stage);
        let end = critic
            .layout()
            .find("edge_att.dense.bias")
            .unwrap()
            .range()
            .end;
        assert_eq!(read, 0..end);
    }
    // Every other actor reads nothing of the critic.
    let d = Dims::default();
    assert!(GnActor::interaction(d).shared_critic_params().is_empty());
    assert!(RnActor::new(d).shared_critic_params().is_empty());
    assert!(FlatActor::new(d).shared_critic_params().is_empty());
}

#[test]
fn in_shared_continuous_edges_carry_both_blocks_coordinates() {
    let d = shared(Dims::continuous(5));
    let g = graph::Graph::interaction(d);
    assert_eq!(g.edge_goal_len(), 6);
    assert_eq!(g.edge_local(), 12);
    // Edge (1, 3): block 1's coordinates, then block 3's.
    let e = g.edges.iter().position(|&e| e == (1, 3)).unwrap();
    assert_eq!(g.edge_goal[6 * e..6 * e + 6], [3, 4, 5, 9, 10, 11]);
    // Semantic edges are the pair's predicates in either wiring; the separate wiring's
    // continuous edges block i's coordinates, as RN's and GN's.
    let semantic = shared(Dims::default());
    assert_eq!(
        graph::Graph::interaction(semantic).edge_goal,
        graph::Graph::new(semantic).edge_goal
    );
    let separate = Dims::continuous(5);
    assert_eq!(
        graph::Graph::interaction(separate),
        graph::Graph::new(separate)
    );
    assert_eq!(graph::Graph::new(d).edge_goal_len(), 3);
}

/// The deterministic action of `actor` on `b` given the critic's parameters `critic`.
fn actor_mean<A: Actor>(actor: &A, p: &[f32], critic: &[f32], b: &OwnedBatch) -> Vec<f32> {
    let mut tape = A::Tape::default();
    let x = GoalObs {
        obs: &b.obs,
        ag: &b.ag,
        g: &b.g,
        batch: b.batch,
    };
    actor.forward(p, critic, &x, &mut tape);
    let (mean, log_std) = actor.head(&tape, b.batch);
    mean.iter().chain(log_std).copied().collect()
}

#[test]
fn in_shared_actor_is_ins_actor_on_the_critics_edge_stage() {
    // Semantic goals, where both wirings have the same edges: the shared actor on the critic's
    // parameters computes, bit for bit, the separate IN actor whose edge stage holds the
    // critic's and whose node stage and readout hold the shared actor's.
    let d = shared(Dims::default());
    let mut rng = Rng::new(3);
    let b = random_batch(d, 5, &mut rng);
    let sac = shared_sac(d, 4);
    let read = sac.actor.shared_critic_params();
    let separate = GnActor::interaction(Dims::default());
    let mut p: Vec<f32> = sac.critic_params[read].to_vec();
    p.extend_from_slice(&sac.actor_params);
    assert_eq!(p.len(), separate.layout().len());
    assert_eq!(
        actor_mean(&sac.actor, &sac.actor_params, &sac.critic_params, &b),
        actor_mean(&separate, &p, &[], &b)
    );
}

#[test]
fn in_shared_actor_reads_the_critics_edge_stage_and_nothing_else() {
    for base in [Dims::default(), Dims::continuous(5)] {
        let d = shared(base);
        let mut rng = Rng::new(5);
        let b = random_batch(d, 4, &mut rng);
        let sac = shared_sac(d, 6);
        let read = sac.actor.shared_critic_params();
        let before = actor_mean(&sac.actor, &sac.actor_params, &sac.critic_params, &b);
        for info in &sac.critic.layout().params {
            let mut critic = sac.critic_params.clone();
            for v in &mut critic[info.range()] {
                *v += 0.1;
            }
            let after = actor_mean(&sac.actor, &sac.actor_params, &critic, &b);
            let in_edge_stage = info.range().start >= read.start && info.range().end <= read.end;
            // An attention key bias shifts every score of a row alike: no effect, by design.
            let no_effect_by_design = info.name.ends_with("_att.k.bias");
            if in_edge_stage && !no_effect_by_design {
                assert_ne!(after, before, "{base:?}: {} is read", info.name);
            } else if !in_edge_stage {
                assert_eq!(after, before, "{base:?}: {} is not read", info.name);
            }
        }
    }
}

#[test]
fn in_shared_backward_matches_finite_differences() {
    // The actor's parameter gradients (the critic's edge stage held fixed), the critic's
    // parameter gradients (its edge stage, the shared MLP, included) and its action gradient.
    for base in [Dims::default(), Dims::continuous(5)] {
        let d = shared(base);
        let kind = d.goal_kind.name();
        check_backward(
            &format!("in shared {kind}"),
            InSharedActor::new(d),
            GnCritic::interaction(d),
        );
        check_backward(
            &format!("in shared {kind} sum"),
            InSharedActor::with_pooling(d, Pooling::Sum),
            GnCritic::with_options(d, false, Pooling::Sum),
        );
    }
}

/// The two losses of an update on `b` as functions of the critic's parameters `critic` (the
/// actor's and the critic target `y` held fixed): (critic loss, policy loss).
fn losses_of_critic(
    sac: &Sac<InSharedActor, GnCritic>,
    critic: &[f32],
    b: &OwnedBatch,
    eps_pi: &[f32],
    y: &[f32],
) -> (f64, f64) {
    let n = b.batch;
    let now = GoalObs {
        obs: &b.obs,
        ag: &b.ag,
        g: &b.g,
        batch: n,
    };
    let mut ct = Default::default();
    sac.critic.forward(critic, &now, &b.actions, &mut ct);
    let (q1, q2) = sac.critic.q(&ct, n);
    let critic_loss = mse(q1, y) as f64 + mse(q2, y) as f64;
    let mut at = Default::default();
    sac.actor.forward(&sac.actor_params, critic, &now, &mut at);
    let (mean, log_std) = sac.actor.head(&at, n);
    let mut sample = SampleTape::default();
    tanh_gaussian_sample(mean, log_std, eps_pi, n, DIM_ACT, &mut sample);
    sac.critic.forward(critic, &now, &sample.action, &mut ct);
    let (q1, q2) = sac.critic.q(&ct, n);
    let alpha = sac.alpha() as f64;
    let policy_loss = (0..n)
        .map(|i| alpha * sample.logp[i] as f64 - q1[i].min(q2[i]) as f64)
        .sum::<f64>()
        / n as f64;
    (critic_loss, policy_loss)
}

#[test]
fn in_shared_edge_stage_learns_from_the_critic_loss_alone() {
    for base in [Dims::default(), Dims::continuous(5)] {
        let d = shared(base);
        let mut rng = Rng::new(7);
        let b = random_batch(d, 6, &mut rng);
        let eps_next: Vec<f32> = (0..6 * DIM_ACT).map(|_| rng.normal_f32()).collect();
        let eps_pi: Vec<f32> = (0..6 * DIM_ACT).map(|_| rng.normal_f32()).collect();
        let mut sac = shared_sac(d, 8);
        sac.gradients(&b.view(), &eps_next, &eps_pi);
        let y = sac.last_target().to_vec();
        let read = sac.actor.shared_critic_params();

        // The critic's gradient is the critic loss's, bit for bit: its backward alone.
        let now = GoalObs {
            obs: &b.obs,
            ag: &b.ag,
            g: &b.g,
            batch: b.batch,
        };
        let mut tape = Default::default();
        sac.critic
            .forward(&sac.critic_params, &now, &b.actions, &mut tape);
        let (q1, q2) = sac.critic.q(&tape, b.batch);
        let (mut dq1, mut dq2) = (vec![0.0; b.batch], vec![0.0; b.batch]);
        mse_backward(q1, &y, &mut dq1);
        mse_backward(q2, &y, &mut dq2);
        let mut alone = vec![0.0f32; sac.critic_params.len()];
        sac.critic.backward(
            &sac.critic_params,
            Some(&mut alone),
            b.batch,
            &mut tape,
            &dq1,
            &dq2,
            None,
        );
        assert_eq!(sac.critic_grad, alone, "{base:?}");

        // It reaches the shared edge MLP and matches finite differences of the critic loss.
        for name in ["mp.l1.weight", "mp.l2.weight", "edge_att.q.weight"] {
            let g = sac.critic.layout().get(&sac.critic_grad, name);
            assert!(
                g.iter().any(|&v| v != 0.0),
                "{base:?}: {name} has no gradient"
            );
        }
        let p0 = sac.critic_params.clone();
        let e = fd_coordinates(
            &format!("in shared {} critic loss", base.goal_kind.name()),
            sac.critic.layout(),
            &p0,
            &sac.critic_grad,
            &mut Rng::new(9),
            |p| losses_of_critic(&sac, p, &b, &eps_pi, &y).0,
        );
        assert!(e < FD_TOL, "{base:?}: {e:.1e}");

        // Yet the policy loss does depend on the edge stage (through the actor's input and the
        // critic's Q): the gradient above leaves its share out. Along a random direction u of
        // the edge stage, both losses' derivatives by finite differences:
        let u: Vec<f32> = read.clone().map(|_| rng.normal_f32()).collect();
        let h = FD_STEP as f64;
        let along = |t: f64| {
            let mut p = p0.clone();
            for (v, &ui) in p[read.clone()].iter_mut().zip(&u) {
                *v += (t * ui as f64) as f32;
            }
            losses_of_critic(&sac, &p, &b, &eps_pi, &y)
        };
        let (plus, minus) = (along(h), along(-h));
        let fd_critic = (plus.0 - minus.0) / (2.0 * h);
        let fd_policy = (plus.1 - minus.1) / (2.0 * h);
        let analytic: f64 = sac.critic_grad[read.clone()]
            .iter()
            .zip(&u)
            .map(|(&g, &ui)| g as f64 * ui as f64)
            .sum();
        let kind = base.goal_kind.name();
        println!(
            "in shared {kind}: along u, critic loss fd {fd_critic:.4e}, policy loss fd \
             {fd_policy:.4e}, the critic's gradient {analytic:.4e}"
        );
        let rel = (fd_critic - analytic).abs() / fd_critic.abs().max(analytic.abs());
        assert!(rel < FD_TOL, "{kind}: {rel:.1e}");
        assert!(fd_policy.abs() > 0.05 * fd_critic.abs(), "{kind}");
    }
}

#[test]
fn in_shared_actor_update_leaves_the_edge_stage_unchanged() {
    // After an update the critic, its edge stage included, is what it is without the actor's
    // gradient; the actor moves.
    let d = shared(Dims::default());
    let mut rng = Rng::new(10);
    let b = random_batch(d, 8, &mut rng);
    let eps: Vec<f32> = (0..8 * DIM_ACT).map(|_| rng.normal_f32()).collect();
    let (mut with_actor, mut without) = (shared_sac(d, 11), shared_sac(d, 11));
    let read = with_actor.actor.shared_critic_params();
    let edge_before = with_actor.critic_params[read.clone()].to_vec();
    with_actor.update(&b.view(), &eps, &eps);
    without.gradients(&b.view(), &eps, &eps);
    without.actor_grad.fill(0.0);
    without.step();
    assert_eq!(with_actor.critic_params, without.critic_params);
    assert_ne!(with_actor.actor_params, without.actor_params);
    // The critic's loss does move the edge stage.
    assert_ne!(with_actor.critic_params[read].to_vec(), edge_before);
}

#[test]
fn in_shared_target_critic_reads_the_online_edge_stage() {
    for (wiring, base) in [
        (InWiring::Shared, shared(Dims::default())),
        (InWiring::Separate, Dims::default()),
    ] {
        let mut rng = Rng::new(12);
        let b = random_batch(base, 8, &mut rng);
        let eps: Vec<f32> = (0..8 * DIM_ACT).map(|_| rng.normal_f32()).collect();
        let mut sac = AnySac::new(Arch::In, base, SacConfig::default(), 13);
        // The edge stage's parameters: the first 12 tensors of IN's critic.
        let (_, critic_layout) = layouts(Arch::In, base, Pooling::Attention);
        let edge = 0..critic_layout.params[11].range().end;
        assert_eq!(critic_layout.params[11].name, "edge_att.dense.bias");
        // Three updates: the target averaged after the second only.
        for k in 1..=3 {
            sac.update(&b.view(), &eps, &eps);
            let (_, critic, target) = sac.params();
            let same = critic[edge.clone()] == target[edge.clone()];
            assert_eq!(same, wiring == InWiring::Shared, "{wiring:?} update {k}");
            // The node stage and the readout are averaged in either wiring.
            assert_ne!(
                critic[edge.end..],
                target[edge.end..],
                "{wiring:?} update {k}"
            );
        }
    }
}

#[test]
fn in_shared_is_invariant_to_relabelling_blocks() {
    for base in [Dims::default(), Dims::continuous(5)] {
        for pooling in [Pooling::Attention, Pooling::Sum] {
            check_permutation_symmetry_in(shared(base), Arch::In, pooling, false);
        }
    }
    // The control on continuous goals: the separate wiring is invariant too.
    check_permutation_symmetry_in(Dims::continuous(5), Arch::In, Pooling::Attention, false);
}

#[test]
fn in_shared_updates_on_one_batch_fit_the_critic() {
    for base in [Dims::default(), Dims::continuous(5)] {
        let d = shared(base);
        let mut rng = Rng::new(21);
        let b = random_batch(d, 32, &mut rng);
        let eps: Vec<f32> = (0..32 * DIM_ACT).map(|_| rng.normal_f32()).collect();
        let mut sac = AnySac::new(Arch::In, d, SacConfig::default(), 2);
        let first = sac.update(&b.view(), &eps, &eps);
        let mut last = first;
        for _ in 0..40 {
            last = sac.update(&b.view(), &eps, &eps);
        }
        assert!(last.critic_loss.is_finite() && last.policy_loss.is_finite());
        assert!(
            last.critic_loss < 0.5 * first.critic_loss,
            "{base:?}: critic loss {} -> {}",
            first.critic_loss,
            last.critic_loss
        );
    }
}
