# No context encoder: plain PPO on the observation (algo=ppo only).
source: none
history_len: 10   # HistoryStack still runs; nothing reads it
