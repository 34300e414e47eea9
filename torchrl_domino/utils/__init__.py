"""Small pieces every layer uses: the machine a process runs on, the compute dtype chosen against a
device, and the one positive-int check. They import torch and nothing else of the package."""
