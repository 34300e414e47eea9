# Seconds, for tests. What it sets depends on the algo: see algo_budget/<algo>_smoke.yaml.
