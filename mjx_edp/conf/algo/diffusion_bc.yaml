name: diffusion_bc
