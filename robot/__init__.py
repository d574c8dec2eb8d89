"""Stage 5: the robot runtime. numpy, python-can and onnxruntime only (a Jetson has no JAX or CAD kernel).

What the runtime shares with training (observation layout and builder, spring feed-forward) lives
here, written once for numpy and jax.numpy arrays alike; `codesign` imports it from here.
"""
