# A reduced budget for 2 CPU cores (minutes). What it sets depends on the algo: see algo_budget/<algo>_cpu.yaml.
