"""Robustness suites of `delay-rl bench`: soaks, faults (crashes, cut links, clock jumps),
fuzzing of input files and of live messages; each says what survived and what was lost."""
