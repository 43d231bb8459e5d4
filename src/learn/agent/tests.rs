//! The networks and the update against the PyTorch reference, parameter counts, and the
//! permutation symmetry of the graph networks.
#![allow(clippy::needless_range_loop)]

use super::reference::Reference;
use super::*;
use crate::learn::nn::{Adam, AdamConfig};
use crate::sim::rng::Rng;

#[test]
fn parameter_counts_match_the_peer() {
    let d = Dims::default();
    let counts = |a: Arch| AnySac::new(a, d, SacConfig::default(), 0).param_counts();
    assert_eq!(counts(Arch::Gn), (234_956, 356_884));
    assert_eq!(counts(Arch::Rn), (46_758, 60_320));
    assert_eq!(counts(Arch::Flat), (97_544, 193_538));
}

#[test]
fn graph_tables_follow_the_goal_layout() {
    let g = graph::Graph::new(Dims::default());
    assert_eq!(g.edges.len(), 20);
    assert_eq!(g.edges[0], (0, 1));
    assert_eq!(g.edges[4], (1, 0));
    assert_eq!(g.edge_goal[0..2], [0, 10]); // close(0,1), above(0,1)
    assert_eq!(g.edge_goal[8..10], [0, 14]); // close{1,0} = close(0,1), above(1,0)
    assert_eq!(g.edge_goal[38..40], [9, 29]); // (4,3): close(3,4), above(4,3)
                                              // Node i's incoming edges are rows 4i .. 4i + 3.
    for (e, &(i, _)) in g.edges.iter().enumerate() {
        assert_eq!(e / 4, i);
    }
}

/// Largest |ours - want| relative to `scale`.
fn scaled_err(ours: &[f32], want: &[f32], scale: f64) -> f64 {
    assert_eq!(ours.len(), want.len());
    ours.iter()
        .zip(want)
        .fold(0.0f64, |m, (&a, &b)| m.max((a as f64 - b as f64).abs()))
        / scale
}

fn max_abs(x: &[f32]) -> f64 {
    x.iter().fold(0.0f64, |m, &v| m.max(v.abs() as f64))
}

/// Tolerances of the reference comparison (f32, a different summation order than PyTorch's).
const TOL_LOSS: f64 = 1e-5; // relative
const TOL_Y: f64 = 1e-5; // relative to max |y|
/// Gradients: per tensor, max |ours - want| relative to the tensor's max |want|, floored at
/// 1e-4 of the network's largest gradient. The floor is for the attention key biases, whose
/// exact gradient is zero (a softmax does not see a constant added to a row of scores): there
/// both sides are rounding noise, 1e-10 against gradients of order 1.
const TOL_GRAD: f64 = 1e-4;
const GRAD_FLOOR: f64 = 1e-4;
/// Parameters after the Adam step: |ours - want| in units of lr. A fresh Adam moves each
/// parameter by lr s(g), s(g) = g / (|g| + 1e-8): where |g| is far above 1e-8 the step hardly
/// depends on the gradient's rounding, and ours must match to this...
const TOL_STEP: f64 = 1e-3;

/// ... plus |s(ours) - s(want)|: where a gradient is zero up to rounding (a dead ReLU unit, the
/// key biases), s amplifies a gradient difference of 1e-10 into a sizeable fraction of lr.
fn adam_direction(g: f32) -> f64 {
    g as f64 / ((g as f64).abs() + 1e-8)
}

/// Load the reference weights, replay its update, compare everything; returns a report.
fn replay_reference<A: Actor, C: Critic>(arch: &str, actor: A, critic: C) -> String {
    let r = Reference::load(arch);
    let mut sac = Sac::new(actor, critic, SacConfig::default(), 0);
    // Same names and shapes as the PyTorch state_dicts.
    for (prefix, layout) in [
        ("actor", sac.actor.layout()),
        ("critic", sac.critic.layout()),
    ] {
        let names: Vec<String> = layout.params.iter().map(|p| p.name.clone()).collect();
        assert_eq!(names, r.under(prefix), "{arch} {prefix} parameter names");
        for p in &layout.params {
            assert_eq!(&p.shape[..], r.shape(&format!("{prefix}/{}", p.name)));
        }
    }
    let actor_layout = sac.actor.layout().clone();
    let critic_layout = sac.critic.layout().clone();
    for p in &actor_layout.params {
        let v = r.get(&format!("actor/{}", p.name));
        actor_layout.set(&mut sac.actor_params, &p.name, v).unwrap();
    }
    for p in &critic_layout.params {
        let v = r.get(&format!("critic/{}", p.name));
        critic_layout
            .set(&mut sac.critic_params, &p.name, v)
            .unwrap();
    }
    sac.sync_target();
    let init_actor = sac.actor_params.clone();
    let init_critic = sac.critic_params.clone();
    let batch = Batch {
        obs: r.get("obs"),
        ag: r.get("ag"),
        g: r.get("g"),
        obs_next: r.get("obs_next"),
        ag_next: r.get("ag_next"),
        actions: r.get("actions"),
        rewards: r.get("rewards"),
        batch: r.shape("obs")[0],
    };
    let stats = sac.update(&batch, r.get("eps_next"), r.get("eps_pi"));

    let mut report = format!("{arch}:");
    let losses = r.get("losses");
    let rel = |a: f32, b: f32| ((a - b).abs() / b.abs().max(1e-6)) as f64;
    let (lc, lp) = (
        rel(stats.critic_loss, losses[0]),
        rel(stats.policy_loss, losses[1]),
    );
    report += &format!(
        "\n  critic loss {} (ref {}) rel err {lc:.1e}; policy loss {} (ref {}) rel err {lp:.1e}",
        stats.critic_loss, losses[0], stats.policy_loss, losses[1]
    );
    assert!(lc < TOL_LOSS && lp < TOL_LOSS, "{report}");
    let ey = scaled_err(sac.last_target(), r.get("y"), max_abs(r.get("y")));
    report += &format!("\n  y: err {ey:.1e}");
    assert!(ey < TOL_Y, "{report}");

    let adam = AdamConfig::default();
    let nets = [
        (
            "actor",
            &actor_layout,
            &sac.actor_grad,
            &init_actor,
            &sac.actor_params,
        ),
        (
            "critic",
            &critic_layout,
            &sac.critic_grad,
            &init_critic,
            &sac.critic_params,
        ),
    ];
    for (net, layout, grad, init, new) in nets {
        let mut worst_grad = (0.0f64, String::new());
        let (mut worst_step, mut sensitive, mut worst_sensitive) = (0.0f64, 0usize, 0.0f64);
        let net_scale = max_abs(r.get(&format!("grad_{net}/{}", layout.params[0].name)));
        let net_scale = layout.params.iter().fold(net_scale, |m, p| {
            m.max(max_abs(r.get(&format!("grad_{net}/{}", p.name))))
        });
        for p in &layout.params {
            let gr = r.get(&format!("grad_{net}/{}", p.name));
            let scale = max_abs(gr).max(GRAD_FLOOR * net_scale);
            let e = scaled_err(&grad[p.range()], gr, scale);
            if std::env::var("REF_VERBOSE").is_ok() {
                let mo = max_abs(&grad[p.range()]);
                eprintln!(
                    "{arch} {net} {}: err {e:.1e} max|ref| {:.2e} max|ours| {mo:.2e}",
                    p.name,
                    max_abs(gr)
                );
            }
            if e > worst_grad.0 {
                worst_grad = (e, p.name.clone());
            }
            let nr = r.get(&format!("new_{net}/{}", p.name));
            let g_ours = &grad[p.range()];
            for (i, ((&ours, &want), &p0)) in new[p.range()]
                .iter()
                .zip(nr)
                .zip(&init[p.range()])
                .enumerate()
            {
                // Compare the moves, in units of lr.
                let d = ((ours - p0) as f64 - (want - p0) as f64).abs() / adam.lr;
                let ds = (adam_direction(g_ours[i]) - adam_direction(gr[i])).abs();
                if d <= TOL_STEP {
                    worst_step = worst_step.max(d);
                } else {
                    sensitive += 1;
                    worst_sensitive = worst_sensitive.max(d);
                    assert!(
                        d <= TOL_STEP + ds,
                        "{arch} {net} {}[{i}]: step off by {d} lr, gradient {} (ref {})",
                        p.name,
                        g_ours[i],
                        gr[i]
                    );
                }
            }
        }
        // Our Adam applied to PyTorch's own gradients gives PyTorch's parameters.
        let mut p = init.clone();
        let mut g = vec![0.0f32; p.len()];
        for info in &layout.params {
            g[info.range()].copy_from_slice(r.get(&format!("grad_{net}/{}", info.name)));
        }
        Adam::new(p.len(), adam).step(&mut p, &g);
        let mut adam_err = 0.0f64;
        for info in &layout.params {
            let nr = r.get(&format!("new_{net}/{}", info.name));
            for (&a, &b) in p[info.range()].iter().zip(nr) {
                adam_err = adam_err.max((a as f64 - b as f64).abs() / adam.lr);
            }
        }
        report += &format!(
            "\n  {net}: grad err {:.1e} (worst {}); step err {worst_step:.1e} lr, except {sensitive} \
             of {} parameters with near-zero gradients (at most {worst_sensitive:.2} lr, as the \
             gradient difference implies); Adam on the reference grads: err {adam_err:.1e} lr",
            worst_grad.0,
            worst_grad.1,
            init.len()
        );
        assert!(worst_grad.0 < TOL_GRAD, "{report}");
        assert!(adam_err < TOL_STEP, "{report}");
    }
    report
}

#[test]
fn flat_update_reproduces_pytorch() {
    let d = Dims::default();
    let report = replay_reference("flat", FlatActor::new(d), FlatCritic::new(d));
    println!("{report}");
}

#[test]
fn rn_update_reproduces_pytorch() {
    let d = Dims::default();
    let report = replay_reference("rn", RnActor::new(d), RnCritic::new(d));
    println!("{report}");
}

#[test]
fn gn_update_reproduces_pytorch() {
    let d = Dims::default();
    let report = replay_reference("gn", GnActor::new(d), GnCritic::new(d));
    println!("{report}");
}

#[test]
fn target_critic_is_averaged_every_second_update() {
    let d = Dims::default();
    let mut rng = Rng::new(3);
    let b = random_batch(d, 8, &mut rng);
    let eps: Vec<f32> = (0..8 * DIM_ACT).map(|_| rng.normal_f32()).collect();
    let mut sac = Sac::new(
        FlatActor::new(d),
        FlatCritic::new(d),
        SacConfig::default(),
        1,
    );
    let t0 = sac.target_params.clone();
    sac.update(&b.view(), &eps, &eps);
    assert_eq!(sac.target_params, t0, "no average after the first update");
    sac.update(&b.view(), &eps, &eps);
    for ((&t, &t_old), &c) in sac.target_params.iter().zip(&t0).zip(&sac.critic_params) {
        assert!((t - (0.95 * t_old + 0.05 * c)).abs() < 1e-6);
    }
}

#[test]
fn repeated_updates_on_one_batch_fit_the_critic() {
    // A sanity check of the whole loop: on a fixed batch the critic loss falls.
    let d = Dims::default();
    for arch in Arch::ALL {
        let mut rng = Rng::new(21);
        let b = random_batch(d, 32, &mut rng);
        let eps: Vec<f32> = (0..32 * DIM_ACT).map(|_| rng.normal_f32()).collect();
        let mut sac = AnySac::new(arch, d, SacConfig::default(), 2);
        let first = sac.update(&b.view(), &eps, &eps);
        let mut last = first;
        for _ in 0..40 {
            last = sac.update(&b.view(), &eps, &eps);
        }
        assert!(
            last.critic_loss.is_finite() && last.policy_loss.is_finite(),
            "{arch:?}"
        );
        assert!(
            last.critic_loss < 0.5 * first.critic_loss,
            "{arch:?}: critic loss {} -> {}",
            first.critic_loss,
            last.critic_loss
        );
    }
}

/// Relabel the blocks of `b` (rows of obs, ag, g): new block k is old block `perm[k]`; the goal
/// entries move with the blocks (a pair's predicates, or a block's coordinates).
pub(super) fn relabel(d: Dims, perm: &[usize], b: &OwnedBatch) -> OwnedBatch {
    let (n, d_obs, d_goal) = (d.n_obj, d.obs(), d.goal());
    let layout = crate::sim::goals::GoalLayout { n_blocks: n };
    let mut out = b.clone();
    for r in 0..b.batch {
        for k in 0..n {
            let (dst, src) = (DIM_BODY + DIM_OBJ * k, DIM_BODY + DIM_OBJ * perm[k]);
            for (o, i) in [(&mut out.obs, &b.obs), (&mut out.obs_next, &b.obs_next)] {
                o[r * d_obs + dst..r * d_obs + dst + DIM_OBJ]
                    .copy_from_slice(&i[r * d_obs + src..r * d_obs + src + DIM_OBJ]);
            }
        }
        if d.goal_kind == crate::sim::goals::GoalKind::Continuous {
            for k in 0..n {
                let (dst, src) = (r * d_goal + 3 * k, r * d_goal + 3 * perm[k]);
                for (o, i) in [(&mut out.g, &b.g), (&mut out.ag, &b.ag)] {
                    o[dst..dst + 3].copy_from_slice(&i[src..src + 3]);
                }
            }
            continue;
        }
        for a in 0..n {
            for c in 0..n {
                if a == c {
                    continue;
                }
                let (pa, pc) = (perm[a], perm[c]);
                let pairs = [
                    (layout.close_index(a, c), layout.close_index(pa, pc)),
                    (layout.above_index(a, c), layout.above_index(pa, pc)),
                ];
                for (dst, src) in pairs {
                    for (o, i) in [(&mut out.g, &b.g), (&mut out.ag, &b.ag)] {
                        o[r * d_goal + dst] = i[r * d_goal + src];
                    }
                }
            }
        }
    }
    out.ag_next = out.ag.clone();
    out
}

/// Q and the action are unchanged when the blocks are relabelled (RN, GN and IN).
fn check_permutation_symmetry(arch: Arch) {
    check_permutation_symmetry_with(arch, Pooling::Attention, false);
}

/// As [`check_permutation_symmetry`], pooling with `pooling`; with `zero_goal` the batch has
/// `g = ag` (deep sets is invariant only then).
pub(super) fn check_permutation_symmetry_with(arch: Arch, pooling: Pooling, zero_goal: bool) {
    check_permutation_symmetry_in(Dims::default(), arch, pooling, zero_goal);
}

/// As [`check_permutation_symmetry_with`], for the networks built from `d` (5 blocks,
/// semantic goals).
pub(super) fn check_permutation_symmetry_in(
    d: Dims,
    arch: Arch,
    pooling: Pooling,
    zero_goal: bool,
) {
    let mut rng = Rng::new(11);
    let batch = 16;
    let mut b = random_batch(d, batch, &mut rng);
    if zero_goal {
        b.g = b.ag.clone();
    }
    let eps: Vec<f32> = (0..batch * DIM_ACT).map(|_| rng.normal_f32()).collect();
    let mut sac = AnySac::with_pooling(arch, d, pooling, SacConfig::default(), 5);
    let run = |sac: &mut AnySac, b: &OwnedBatch| {
        let x = GoalObs {
            obs: &b.obs,
            ag: &b.ag,
            g: &b.g,
            batch,
        };
        let mut a = vec![0.0; batch * DIM_ACT];
        let mut q = (vec![0.0; batch], vec![0.0; batch]);
        sac.act(&x, Some(&eps), &mut a);
        sac.q_values(&x, &b.actions, &mut q.0, &mut q.1);
        (a, q.0, q.1)
    };
    let (a0, q10, q20) = run(&mut sac, &b);
    // Sanity: the outputs depend on the blocks at all (a non-symmetric change moves them).
    let mut moved = b.clone();
    moved.obs[DIM_BODY] += 1.0;
    let (_, q1m, _) = run(&mut sac, &moved);
    assert!((q1m[0] - q10[0]).abs() > 1e-6);
    for perm in [[1, 0, 2, 3, 4], [4, 2, 0, 1, 3], [1, 2, 3, 4, 0]] {
        let p = relabel(d, &perm, &b);
        assert_ne!(p.obs, b.obs);
        let (a1, q11, q21) = run(&mut sac, &p);
        let err = |x: &[f32], y: &[f32]| {
            x.iter()
                .zip(y)
                .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()))
                .fold(0.0f32, f32::max)
        };
        let (ea, eq1, eq2) = (err(&a1, &a0), err(&q11, &q10), err(&q21, &q20));
        assert!(
            ea < 1e-5 && eq1 < 1e-5 && eq2 < 1e-5,
            "{arch:?} {pooling:?} {d:?} {perm:?}: action {ea:.1e}, q1 {eq1:.1e}, q2 {eq2:.1e}"
        );
    }
}

#[test]
fn rn_is_invariant_to_relabelling_blocks() {
    check_permutation_symmetry(Arch::Rn);
}

#[test]
fn gn_is_invariant_to_relabelling_blocks() {
    check_permutation_symmetry(Arch::Gn);
}

/// Relabelling the blocks of a batch with `g != ag` changes `arch`'s q1.
pub(super) fn check_relabelling_changes_q(arch: Arch) {
    let d = Dims::default();
    let mut rng = Rng::new(11);
    let b = random_batch(d, 4, &mut rng);
    let p = relabel(d, &[1, 0, 2, 3, 4], &b);
    let mut sac = AnySac::new(arch, d, SacConfig::default(), 5);
    let mut q = |b: &OwnedBatch| {
        let x = GoalObs {
            obs: &b.obs,
            ag: &b.ag,
            g: &b.g,
            batch: 4,
        };
        let (mut q1, mut q2) = (vec![0.0; 4], vec![0.0; 4]);
        sac.q_values(&x, &b.actions, &mut q1, &mut q2);
        q1
    };
    let (q0, q1) = (q(&b), q(&p));
    assert!(q0.iter().zip(&q1).any(|(a, b)| (a - b).abs() > 1e-4));
}

#[test]
fn flat_is_not_invariant_to_relabelling_blocks() {
    // The control: the same relabelling changes the flat network's output.
    check_relabelling_changes_q(Arch::Flat);
}

/// `cargo test --release --lib agent::tests::bench -- --ignored --nocapture`; `BENCH_ARCHS`
/// (for example `gn,rn`) and `BENCH_SECONDS` (default 5) narrow it down.
#[test]
#[ignore]
fn bench_updates_per_second() {
    let archs = std::env::var("BENCH_ARCHS").unwrap_or_else(|_| "flat,rn,gn".into());
    let seconds = std::env::var("BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5.0);
    println!("matmul kernel: {}", crate::learn::nn::matmul_kernel());
    for arch in archs.split(',') {
        let arch: Arch = arch.parse().unwrap();
        let ups = bench_sac_updates(arch, seconds);
        println!("sac_update_{} {ups:.1} updates/s", arch.name());
    }
}

#[test]
fn tuned_entropy_moves_alpha_towards_the_target_entropy() {
    // With the target far above the policy's entropy (-log pi), alpha must grow; far below,
    // shrink. Fixed alpha never moves.
    let d = Dims::default();
    let mut rng = Rng::new(5);
    let b = random_batch(d, 16, &mut rng);
    let eps: Vec<f32> = (0..16 * DIM_ACT).map(|_| rng.normal_f32()).collect();
    for (target, grows) in [(100.0, true), (-100.0, false)] {
        let config = SacConfig {
            tune_alpha: true,
            target_entropy: target,
            ..SacConfig::default()
        };
        let mut sac = AnySac::new(Arch::Flat, d, config, 1);
        let before = sac.alpha();
        for _ in 0..5 {
            sac.update(&b.view(), &eps, &eps);
        }
        let after = sac.alpha();
        assert_eq!(
            after > before,
            grows,
            "target {target}: alpha {before} -> {after}"
        );
    }
    let mut fixed = AnySac::new(Arch::Flat, d, SacConfig::default(), 1);
    fixed.update(&b.view(), &eps, &eps);
    assert_eq!(fixed.alpha(), 0.2);
}

/// A step cut into parts (one per training thread) gives the bytes of the whole step, for
/// any number of parts, with the target averaged and, for IN's shared wiring, the shared
/// edge stage copied.
#[test]
fn a_step_in_parts_gives_the_bytes_of_the_whole_step() {
    for (arch, wiring) in [(Arch::Rn, InWiring::Separate), (Arch::In, InWiring::Shared)] {
        let dims = Dims {
            in_wiring: wiring,
            ..Dims::semantic(3)
        };
        let config = SacConfig {
            tune_alpha: true,
            target_every: 1,
            ..SacConfig::default()
        };
        let fresh = || {
            let mut sac = AnySac::new(arch, dims, config, 5);
            let mut rng = Rng::new(9);
            let (ga, gc) = sac.grads_mut();
            for g in ga.iter_mut().chain(gc.iter_mut()) {
                *g = rng.range_f32(-1.0, 1.0);
            }
            *sac.alpha_grad_mut() = 0.25;
            sac
        };
        let mut whole = fresh();
        whole.step();
        whole.step();
        for n in [1, 2, 3, 7] {
            let mut parts = fresh();
            for _ in 0..2 {
                for mut part in parts.step_parts(n) {
                    part.apply();
                }
            }
            assert!(
                parts.params() == whole.params() && parts.scalars() == whole.scalars(),
                "{arch:?}: {n} parts"
            );
        }
    }
}

#[test]
fn part_ranges_cover_the_vector_in_order() {
    assert_eq!(part_ranges(10, 3), vec![0..4, 4..7, 7..10]);
    assert_eq!(part_ranges(2, 3), vec![0..1, 1..2, 2..2]);
    let mut v = [1, 2, 3, 4, 5];
    let parts = split_parts(&mut v, &part_ranges(5, 2));
    assert_eq!(parts, vec![&mut [1, 2, 3][..], &mut [4, 5][..]]);
}
