//! The MLPs every network is built from: the actor's readout (hidden ReLU layers, then a mean
//! head and a log-std head, [`ActorHead`]), the Q head ([`q_head`]), and the edge and node MLPs
//! ([`mlp2`], stacked twice in the paper's RN and DS: [`Stacked`]). All work on rows: rows x in to
//! rows x out.

use crate::learn::nn::{ensure_len, Layout, Linear, Mlp, MlpTape};

/// `trunk` (Linear-ReLU layers) feeding two Linear heads, mean and log-std (raw: the clamp is
/// part of the policy sample).
#[derive(Clone, Debug)]
pub struct ActorHead {
    pub trunk: Mlp,
    pub mean: Linear,
    pub log_std: Linear,
}

#[derive(Clone, Debug, Default)]
pub struct ActorHeadTape {
    trunk: MlpTape<f32>,
    pub mean: Vec<f32>,
    pub log_std: Vec<f32>,
    d_hidden: Vec<f32>,
}

impl ActorHeadTape {
    /// (mean, raw log-std) of the last forward pass, rows x 4 each.
    pub fn outputs(&self, rows: usize) -> (&[f32], &[f32]) {
        let n = rows * super::DIM_ACT;
        (&self.mean[..n], &self.log_std[..n])
    }
}

impl ActorHead {
    /// Registers `{prefix}{name}` for each hidden layer (name, in, out), then `{prefix}mean`
    /// and `{prefix}log_std`.
    pub fn new(layout: &mut Layout, prefix: &str, hidden: &[(&str, usize, usize)]) -> ActorHead {
        let layers: Vec<Linear> = hidden
            .iter()
            .map(|&(name, i, o)| layout.linear(&format!("{prefix}{name}"), i, o, false))
            .collect();
        let h = layers[layers.len() - 1].out;
        let mean = layout.linear(&format!("{prefix}mean"), h, super::DIM_ACT, false);
        let log_std = layout.linear(&format!("{prefix}log_std"), h, super::DIM_ACT, false);
        ActorHead {
            trunk: Mlp {
                layers,
                relu_last: true,
            },
            mean,
            log_std,
        }
    }

    pub fn forward(&self, p: &[f32], x: &[f32], rows: usize, tape: &mut ActorHeadTape) {
        let a = self.mean.out;
        ensure_len(&mut tape.mean, rows * a);
        ensure_len(&mut tape.log_std, rows * a);
        let h = self.trunk.forward(p, x, rows, &mut tape.trunk);
        self.mean.forward(p, h, rows, &mut tape.mean);
        self.log_std.forward(p, h, rows, &mut tape.log_std);
    }

    /// Backward given dL/dmean and dL/d(raw log-std); adds to `grad`, writes `dx` if given.
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        p: &[f32],
        grad: &mut [f32],
        x: &[f32],
        rows: usize,
        tape: &mut ActorHeadTape,
        d_mean: &[f32],
        d_log_std: &[f32],
        dx: Option<&mut [f32]>,
    ) {
        let hw = self.trunk.out();
        ensure_len(&mut tape.d_hidden, rows * hw);
        let hidden = &tape.trunk.acts[tape.trunk.acts.len() - 1];
        // Both heads read the same hidden layer: their input gradients add up.
        for (k, (head, dy)) in [(&self.mean, d_mean), (&self.log_std, d_log_std)]
            .into_iter()
            .enumerate()
        {
            let d_hidden = Some(&mut tape.d_hidden[..]);
            head.backward(p, Some(&mut *grad), hidden, dy, rows, d_hidden, k == 1);
        }
        self.trunk.backward(
            p,
            Some(&mut *grad),
            x,
            rows,
            &mut tape.trunk,
            &tape.d_hidden,
            dx,
            false,
        );
    }
}

/// `{prefix}l1`, `{prefix}l2`: Linear-ReLU-Linear-ReLU (the peer's `MLP2`, Xavier init).
pub fn mlp2(layout: &mut Layout, prefix: &str, inp: usize, hid: usize, out: usize) -> Mlp {
    Mlp {
        layers: vec![
            layout.linear(&format!("{prefix}l1"), inp, hid, false),
            layout.linear(&format!("{prefix}l2"), hid, out, false),
        ],
        relu_last: true,
    }
}

/// An edge or node MLP ([`mlp2`]), followed with [`super::Dims::stacked_mlp`] by a second one
/// of the same output width: `Linear(out, 256) - ReLU - Linear(256, out) - ReLU` on every row
/// (docs/learning.md#matched-capacity).
#[derive(Clone, Debug)]
pub struct Stacked {
    pub first: Mlp,
    pub second: Option<Mlp>,
}

#[derive(Clone, Debug, Default)]
pub struct StackedTape {
    first: MlpTape<f32>,
    second: MlpTape<f32>,
    /// dL/d(first's output), when there is a second MLP.
    d_mid: Vec<f32>,
}

impl Stacked {
    /// `{prefix}l1`, `{prefix}l2` from `inp` to `out`, and when `stacked`
    /// `{prefix_without_dot}_stack.l1`, `.l2` from `out` to `out` (`mp.` and `mp_stack.`).
    pub fn new(
        layout: &mut Layout,
        prefix: &str,
        inp: usize,
        out: usize,
        stacked: bool,
    ) -> Stacked {
        let first = mlp2(layout, prefix, inp, super::HIDDEN, out);
        let second = stacked.then(|| {
            let base = prefix.strip_suffix('.').unwrap_or(prefix);
            mlp2(layout, &format!("{base}_stack."), out, super::HIDDEN, out)
        });
        Stacked { first, second }
    }

    pub fn out(&self) -> usize {
        self.first.out()
    }

    /// Forward over `rows` rows of `x`; returns the output (rows x out), kept in the tape.
    pub fn forward<'t>(
        &self,
        p: &[f32],
        x: &[f32],
        rows: usize,
        tape: &'t mut StackedTape,
    ) -> &'t [f32] {
        let mid = self.first.forward(p, x, rows, &mut tape.first);
        match &self.second {
            None => mid,
            Some(second) => second.forward(p, mid, rows, &mut tape.second),
        }
    }

    /// The output of the last forward pass (rows x out).
    pub fn output<'t>(&self, tape: &'t StackedTape, rows: usize) -> &'t [f32] {
        let acts = match &self.second {
            None => &tape.first.acts,
            Some(_) => &tape.second.acts,
        };
        &acts[acts.len() - 1][..rows * self.out()]
    }

    /// Backward given `d_out` (rows x out) and the forward pass's `x`: adds the parameter
    /// gradients to `grad` (when given) and writes, or adds, `dx` (when given).
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        p: &[f32],
        mut grad: Option<&mut [f32]>,
        x: &[f32],
        rows: usize,
        tape: &mut StackedTape,
        d_out: &[f32],
        dx: Option<&mut [f32]>,
        accumulate_dx: bool,
    ) {
        let d_first = match &self.second {
            None => d_out,
            Some(second) => {
                ensure_len(&mut tape.d_mid, rows * self.out());
                let mid = &tape.first.acts[tape.first.acts.len() - 1];
                second.backward(
                    p,
                    grad.as_deref_mut(),
                    mid,
                    rows,
                    &mut tape.second,
                    d_out,
                    Some(&mut tape.d_mid),
                    false,
                );
                &tape.d_mid
            }
        };
        self.first.backward(
            p,
            grad,
            x,
            rows,
            &mut tape.first,
            d_first,
            dx,
            accumulate_dx,
        );
    }
}

/// `{prefix}l1`, `{prefix}l2`: a Q head Linear-ReLU-Linear(1) (the peer's `QHead`).
pub fn q_head(layout: &mut Layout, prefix: &str, inp: usize) -> Mlp {
    Mlp {
        layers: vec![
            layout.linear(&format!("{prefix}l1"), inp, super::HIDDEN, false),
            layout.linear(&format!("{prefix}l2"), super::HIDDEN, 1, false),
        ],
        relu_last: false,
    }
}
