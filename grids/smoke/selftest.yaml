# Check a new cluster: six short jobs that log, checkpoint and finish.
name: selftest
experiment: selftest
seeds: 3
grid:
  steps: [20, 40]
config:
  sleep_s: 0.01
  checkpoint_every: 10
