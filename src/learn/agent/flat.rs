//! Flat actor-critic: `[obs, g - ag]` through Linear-ReLU-Linear-ReLU and the heads; the
//! critic is two copies of Linear-ReLU-Linear-ReLU-Linear on `[obs, g - ag, act]` (two hidden
//! layers, as in every branch of the authors' code). With [`Dims::flat_hidden_layers`] 3 actor
//! and critics have a third hidden Linear(256, 256)-ReLU (`l3`; `q1.4` and `q2.4`, the output
//! layer moving to `.6`).

use super::graph::take_cols;
use super::{maybe, Actor, ActorHead, ActorHeadTape, Critic, Dims, GoalObs, DIM_ACT, HIDDEN};
use crate::learn::nn::{ensure_len, Layout, Mlp, MlpTape};

/// `[obs, g - ag, act?]`, batch x (obs + goal (+ 4)).
fn flat_inputs(d: Dims, x: &GoalObs, act: Option<&[f32]>, out: &mut [f32]) {
    let (d_obs, d_goal) = (d.obs(), d.goal());
    let w = d_obs + d_goal + if act.is_some() { DIM_ACT } else { 0 };
    for b in 0..x.batch {
        let row = &mut out[b * w..(b + 1) * w];
        row[..d_obs].copy_from_slice(&x.obs[b * d_obs..(b + 1) * d_obs]);
        for k in 0..d_goal {
            row[d_obs + k] = x.g[b * d_goal + k] - x.ag[b * d_goal + k];
        }
        if let Some(a) = act {
            row[d_obs + d_goal..].copy_from_slice(&a[b * DIM_ACT..(b + 1) * DIM_ACT]);
        }
    }
}

#[derive(Clone, Debug)]
pub struct FlatActor {
    dims: Dims,
    layout: Layout,
    head: ActorHead,
}

#[derive(Clone, Debug, Default)]
pub struct FlatActorTape {
    x: Vec<f32>,
    head: ActorHeadTape,
}

impl FlatActor {
    pub fn new(dims: Dims) -> FlatActor {
        let mut layout = Layout::new();
        let inp = dims.obs() + dims.goal();
        let names: Vec<String> = (1..=dims.flat_hidden_layers)
            .map(|k| format!("l{k}"))
            .collect();
        let hidden: Vec<(&str, usize, usize)> = names
            .iter()
            .enumerate()
            .map(|(k, name)| (name.as_str(), if k == 0 { inp } else { HIDDEN }, HIDDEN))
            .collect();
        let head = ActorHead::new(&mut layout, "", &hidden);
        FlatActor { dims, layout, head }
    }
}

impl Actor for FlatActor {
    type Tape = FlatActorTape;

    fn forward(&self, p: &[f32], _critic: &[f32], x: &GoalObs, tape: &mut FlatActorTape) {
        ensure_len(&mut tape.x, x.batch * self.head.trunk.inp());
        flat_inputs(self.dims, x, None, &mut tape.x);
        self.head.forward(p, &tape.x, x.batch, &mut tape.head);
    }

    fn head<'t>(&self, tape: &'t FlatActorTape, batch: usize) -> (&'t [f32], &'t [f32]) {
        tape.head.outputs(batch)
    }

    fn backward(
        &self,
        p: &[f32],
        grad: &mut [f32],
        batch: usize,
        tape: &mut FlatActorTape,
        d_mean: &[f32],
        d_log_std: &[f32],
    ) {
        self.head.backward(
            p,
            grad,
            &tape.x,
            batch,
            &mut tape.head,
            d_mean,
            d_log_std,
            None,
        );
    }

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn dims(&self) -> Dims {
        self.dims
    }
}

#[derive(Clone, Debug)]
pub struct FlatCritic {
    dims: Dims,
    layout: Layout,
    /// The twin Q networks `q1`, `q2`.
    q: [Mlp; 2],
}

#[derive(Clone, Debug, Default)]
pub struct FlatCriticTape {
    x: Vec<f32>,
    q: [MlpTape<f32>; 2],
    dx: Vec<f32>,
}

impl FlatCritic {
    pub fn new(dims: Dims) -> FlatCritic {
        let mut layout = Layout::new();
        let inp = dims.obs() + dims.goal() + DIM_ACT;
        // nn.Sequential(Linear, ReLU, Linear, ReLU, Linear): the Linears are items 0, 2, 4
        // (0, 2, 4, 6 with a third hidden layer).
        let hidden = dims.flat_hidden_layers;
        let q = ["q1", "q2"].map(|name| {
            let mut layers = vec![layout.linear(&format!("{name}.0"), inp, HIDDEN, false)];
            for k in 1..hidden {
                layers.push(layout.linear(&format!("{name}.{}", 2 * k), HIDDEN, HIDDEN, false));
            }
            layers.push(layout.linear(&format!("{name}.{}", 2 * hidden), HIDDEN, 1, false));
            Mlp {
                layers,
                relu_last: false,
            }
        });
        FlatCritic { dims, layout, q }
    }
}

impl Critic for FlatCritic {
    type Tape = FlatCriticTape;

    fn forward(&self, p: &[f32], x: &GoalObs, act: &[f32], tape: &mut FlatCriticTape) {
        ensure_len(&mut tape.x, x.batch * self.q[0].inp());
        flat_inputs(self.dims, x, Some(act), &mut tape.x);
        for (q, qt) in self.q.iter().zip(&mut tape.q) {
            q.forward(p, &tape.x, x.batch, qt);
        }
    }

    fn q<'t>(&self, tape: &'t FlatCriticTape, batch: usize) -> (&'t [f32], &'t [f32]) {
        let last = self.q[0].layers.len() - 1;
        (
            &tape.q[0].acts[last][..batch],
            &tape.q[1].acts[last][..batch],
        )
    }

    fn backward(
        &self,
        p: &[f32],
        mut grad: Option<&mut [f32]>,
        batch: usize,
        tape: &mut FlatCriticTape,
        dq1: &[f32],
        dq2: &[f32],
        d_act: Option<&mut [f32]>,
    ) {
        let w = self.q[0].inp();
        let want_dx = d_act.is_some();
        ensure_len(&mut tape.dx, batch * w);
        // Both Q networks read the same input: their input gradients add up.
        for (k, dq) in [dq1, dq2].into_iter().enumerate() {
            self.q[k].backward(
                p,
                grad.as_deref_mut(),
                &tape.x,
                batch,
                &mut tape.q[k],
                dq,
                maybe(&mut tape.dx, want_dx),
                k == 1,
            );
        }
        if let Some(da) = d_act {
            // The action is the last 4 input columns.
            take_cols(&tape.dx, w, w - DIM_ACT, DIM_ACT, batch, da);
        }
    }

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn dims(&self) -> Dims {
        self.dims
    }
}
