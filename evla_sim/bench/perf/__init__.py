"""Speed benchmarks: the sensor kernels against naive references, the env pipeline, policy
inference, and an expert episode's renders by phase."""
