name: diffusion_ql
