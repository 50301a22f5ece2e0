"""mjx_edp: Efficient Diffusion Policies (Kang et al., NeurIPS 2023) on MuJoCo MJX tasks, in JAX."""

__version__ = "0.1.0"
