"""LLMM3P Bench: seeded mission generators, the benchmark generator and its oracle check.

`uav`, `modalities` and `compositions` draw missions (the benchmark scripts in `benchmarks/` use
them too); `generate` plans and makes the paper's 1,316 samples (instruction, environment, IR,
mission, reference metrics, required primitives); `oracle` re-solves every sample and checks
its expected status. Nothing is imported here, so `import m3pdsl.bench.uav` stays light.
"""
