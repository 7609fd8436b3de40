"""GLE kernels ``K = Σ_i e_i e_iᵀ / μ_i`` and the bases they are built from.

- :mod:`~arap_gle.kernels.protocol`: what every kernel serves (and the optional capabilities);
- :mod:`~arap_gle.kernels.basis`: any explicit basis with penalties;
- :mod:`~arap_gle.kernels.spectral` / :mod:`~arap_gle.kernels.eigenbasis`: truncated
  Laplace–Beltrami eigenbases;
- :mod:`~arap_gle.kernels.exact`: the untruncated gradient and bi-Laplacian kernels;
- :mod:`~arap_gle.kernels.diffusion` / :mod:`~arap_gle.kernels.wavelets`: diffusion
  operators and diffusion wavelets (paper §6);
- :mod:`~arap_gle.kernels.localized`: a localised heat frame around each handle set, for
  local multi-scale edits at any size without an ROI (issue 21 step 4);
- :mod:`~arap_gle.kernels.roi`: any of them on a region of interest (``roi=``), served on
  the mesh's ids;
- :mod:`~arap_gle.kernels.spec`: kernels from a scene's ``[method.kernel]`` table.
"""
from .basis import BasisKernel
from .eigenbasis import eigenbasis
from .exact import ExactKernel
from .localized import LocalHeatFrame, LocalWaveletKernel
from .protocol import Kernel, KernelProtocol
from .spec import make_kernel
from .spectral import SpectralKernel, spectral_penalty
from .wavelets import WaveletKernel

__all__ = ["Kernel", "KernelProtocol", "BasisKernel", "SpectralKernel", "ExactKernel",
           "WaveletKernel", "LocalWaveletKernel", "LocalHeatFrame", "spectral_penalty", "eigenbasis", "make_kernel"]
