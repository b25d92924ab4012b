"""Whole learning runs as jitted loops, for the offline experiments and benchmarks.

Every update they make is ``learning_step.learning_step``, the kernel ``TDAgent.learn`` calls
too (the live learner, the replay of a bag), and they select by ``td.epsilon_greedy`` and step
the environments' kernels: a run here and a step-by-step run through ``TDAgent`` are one
algorithm.
"""
