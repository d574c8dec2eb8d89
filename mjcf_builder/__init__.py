"""Stage 2b: the closed-chain MuJoCo model of a design, and batched model fields for many designs."""
