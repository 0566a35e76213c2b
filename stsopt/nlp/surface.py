"""The NLP of a 2-D manifold q(s_h, s_v) for horizontal and vertical hand force.

q(s_h, s_v) = C W Phi(s_h, s_v)^T with the tensor-product basis
(`stsopt.manifold.basis.TensorBasis`), s_h = f_h / f_max and
s_v = (f_v - fv_min) / (fv_max - fv_min). The own force of a sample is
(s_h f_max, fv_min + s_v (fv_max - fv_min)), and the static ZMP is the full
model of paper eq. 1 (hand x positions and the vertical force).

Samples are uniform grids of the unit square: the cost grid
(`manifold_samples` x `sampling.vertical_samples`; the conditional cost uses
`conditional.manifold_samples` along s_h) and the constraint grid
(`sampling.constraint_samples` x `sampling.vertical_constraint_samples`).
The kinematics are evaluated once per distinct sample (mapped), and the
coordinates at the samples are lifted into variables as in the 1-D NLP.

Costs, each averaged over the vertical samples so that they sit on the
scale of the 1-D costs:
- standard: sum over samples of (ZMP - centre)^2 at the own force;
- robust: at every sample, the hinge-squared band violation summed over
  the horizontal force samples and averaged over the vertical ones
  (`sampling.vertical_force_samples` in [fv_min, fv_max]): the whole box;
- conditional: the force weights are a product of Gaussians around the own
  force, sigma = `conditional.force_sigma` horizontally and
  sigma (fv_max - fv_min) / f_max vertically (the same width in s),
  normalised per sample; the motion terms act along s_h on every s_v row.

This module gives the basis and the sample grids; the terms evaluate on
`stsopt.nlp.terms.SamplesSurface` (the own force, the force box and its
weights, the motion along s_h), and `stsopt.nlp.builder.build` assembles the
NLP as for a 1-D manifold.
"""

from __future__ import annotations

import numpy as np

from stsopt.manifold.basis import Basis, TensorBasis, grid_points


def surface_basis(problem) -> TensorBasis:
    """The tensor-product basis of a 2-D problem."""
    width = problem.basis.rbf_width
    return TensorBasis(Basis(problem.basis_kind, problem.basis_size, width),
                       Basis(problem.basis_kind, problem.basis.n_vertical, width))


def surface_samples(problem) -> tuple[np.ndarray, np.ndarray]:
    """(cost points, constraint points), each (N, 2) with s_v fastest."""
    m = problem.sampling
    return (grid_points(problem.manifold_samples, m.vertical_samples),
            grid_points(m.constraint_samples, m.vertical_constraint_samples))
