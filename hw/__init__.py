"""The neuromorphic chip model: the layer inventory of a compiled graph (`graph`), the
Thruster-V2 core's cycles, current and energy (`core`), and the SNN literature's and
NeuroBench's accounting (`accounting`). Knows nothing of training or of the agents."""
