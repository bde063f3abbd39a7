//! One type for every segmentation network, so training, evaluation and export have one path:
//! [`Net`] is a DT-FCN ([`Network`], its own tuned code) or a graph network ([`GraphNet`]).

use super::arch::{ArchKind, Architecture};
use super::dtfcn::Network;
use super::ops::{LossStats, Real, Targets};
use super::graph::GraphNet;
use super::ModelError;
use motionlake_random::SplitMix64;

/// A segmentation network of any family.
#[derive(Debug, Clone, PartialEq)]
pub enum Net<R> {
    /// DT-FCN.
    DtFcn(Network<R>),
    /// Dense-FFN, ED-TCN, DilatedTCN or Bi-LSTM.
    Graph(GraphNet<R>),
}

/// The network trained and exported: `f32`.
pub type Model = Net<f32>;

impl<R> From<Network<R>> for Net<R> {
    fn from(n: Network<R>) -> Net<R> {
        Net::DtFcn(n)
    }
}

impl<R> From<GraphNet<R>> for Net<R> {
    fn from(n: GraphNet<R>) -> Net<R> {
        Net::Graph(n)
    }
}

impl<R: Real> Net<R> {
    /// A freshly initialized network of `architecture`'s family, from a seed.
    pub fn new(architecture: Architecture, seed: u64) -> Result<Net<R>, ModelError> {
        Ok(match architecture.kind {
            ArchKind::Dtfcn => Net::DtFcn(Network::new(architecture, seed)?),
            _ => Net::Graph(GraphNet::new(architecture, seed)?),
        })
    }

    /// Its shape.
    pub fn architecture(&self) -> &Architecture {
        match self {
            Net::DtFcn(n) => &n.architecture,
            Net::Graph(n) => &n.architecture,
        }
    }

    /// Class probabilities `[classes][frames]` for an input `[3·H][frames]` of bytes (0..255).
    pub fn forward(&self, input: &[R], frames: usize) -> Result<Vec<R>, ModelError> {
        match self {
            Net::DtFcn(n) => n.forward(input, frames),
            Net::Graph(n) => n.forward(input, frames),
        }
    }

    /// One sample's loss and gradient (added into `grad`, a [`zeros_like`](Self::zeros_like)).
    pub fn loss_and_gradient(
        &self,
        input: &[R],
        frames: usize,
        targets: &Targets,
        scale: f64,
        dropout: Option<(&mut SplitMix64, f64)>,
        grad: &mut Net<R>,
    ) -> Result<LossStats, ModelError> {
        match (self, grad) {
            (Net::DtFcn(n), Net::DtFcn(g)) => n.loss_and_gradient(input, frames, targets, scale, dropout, g),
            (Net::Graph(n), Net::Graph(g)) => n.loss_and_gradient(input, frames, targets, scale, dropout, g),
            _ => Err(ModelError::new("the gradient is not of the network's family")),
        }
    }

    /// A zeroed gradient of the same shape.
    pub fn zeros_like(&self) -> Net<R> {
        match self {
            Net::DtFcn(n) => Net::DtFcn(n.zeros_like()),
            Net::Graph(n) => Net::Graph(n.zeros_like()),
        }
    }

    /// Every parameter slice, in a fixed order.
    pub fn parameters(&self) -> Vec<&[R]> {
        match self {
            Net::DtFcn(n) => n.parameters().collect(),
            Net::Graph(n) => n.parameters(),
        }
    }

    /// Every parameter slice, as [`parameters`](Self::parameters).
    pub fn parameters_mut(&mut self) -> Vec<&mut [R]> {
        match self {
            Net::DtFcn(n) => n.parameters_mut().collect(),
            Net::Graph(n) => n.parameters_mut(),
        }
    }

    /// Adds `other` into `self` (gradient reduction).
    pub fn accumulate(&mut self, other: &Net<R>) {
        for (a, b) in self.parameters_mut().into_iter().zip(other.parameters()) {
            for (x, y) in a.iter_mut().zip(b) {
                *x += *y;
            }
        }
    }

    /// The same network in another precision.
    pub fn convert<S: Real>(&self) -> Net<S> {
        match self {
            Net::DtFcn(n) => Net::DtFcn(n.convert()),
            Net::Graph(n) => Net::Graph(n.convert()),
        }
    }
}
