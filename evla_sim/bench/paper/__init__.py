"""The paper study: its plans (datasets, policies, evaluations), the resumable pipeline that runs
them, and the sim-vs-paper tables."""
