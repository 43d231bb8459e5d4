//! The actor's readout: hidden ReLU layers, then a mean head and a log-std head.

use crate::nn::{ensure_len, AttentionPool, Layout, Linear, Mlp, MlpTape};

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
        self.mean.backward(
            p,
            Some(&mut *grad),
            hidden,
            d_mean,
            rows,
            Some(&mut tape.d_hidden),
            false,
        );
        self.log_std.backward(
            p,
            Some(&mut *grad),
            hidden,
            d_log_std,
            rows,
            Some(&mut tape.d_hidden),
            true,
        );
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

/// `{prefix}q`, `k`, `v`, `dense`: one-head self-attention of width `h`, summed over the set.
/// The peer does not apply its Xavier init to these: they keep PyTorch's default.
pub fn attention(layout: &mut Layout, prefix: &str, h: usize) -> AttentionPool {
    AttentionPool {
        q: layout.linear(&format!("{prefix}q"), h, h, true),
        k: layout.linear(&format!("{prefix}k"), h, h, true),
        v: layout.linear(&format!("{prefix}v"), h, h, true),
        out: layout.linear(&format!("{prefix}dense"), h, h, true),
        h,
    }
}
