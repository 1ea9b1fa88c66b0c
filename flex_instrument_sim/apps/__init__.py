"""The commands: the CLI, the paper study, the demo and the benchmarks (on top of every other layer)."""
