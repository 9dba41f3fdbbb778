"""Sweeps: presets of conditions and variants, episode jobs and their executors, reports,
recordings compared episode by episode, and the statistics of success rates."""
