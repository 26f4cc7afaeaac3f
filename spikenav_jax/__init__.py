"""The agents: neurons, backbones, SSE, SPN and their ANN twins."""
