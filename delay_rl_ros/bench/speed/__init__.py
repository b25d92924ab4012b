"""Speed and accuracy suites of `delay-rl bench`: figures with a target (steps/s, latency,
missed messages, identification error), each against a baseline measured in the same run."""
