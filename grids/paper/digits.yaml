# The image pipeline on the image set available offline: scikit-learn's 8 x 8 digits (1797 images, padded
# to 16 x 16, a seeded 80/20 split), conv vs MLP vs RPP, 5 seeds, Adam 3e-3, cosine, 50 epochs, batch 128.
name: digits
experiment: cifar10
seeds: 5
grid:
  model: [conv, mlp, rpp]
config:
  dataset: digits
  optimizer: adam
  lr: 0.003
  epochs: 50
  eval_every: 5
  checkpoint_every: 10
