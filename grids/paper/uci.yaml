# RPP paper 5.4 / C.2, UCI: conv vs fully connected (mlp) vs RPP (conv + fully connected) on tabular data
# laid out on a grid, where the convolution's translation prior is wrong. The original code's protocol
# (experiments/UCI/, docs/original-code/transition-cifar-uci.md C): its paper data sets, first 80% of
# the rows train in file order, no standardisation, 4 blocks of 32 channels, Adam 1e-3, 3000 epochs,
# batch 500, RPP weight decays conv 1e-4 / basic 1e-2, baselines unregularised; 10 re-initialisations.
# The data are not downloadable here: put <name>/<name>.mat (the UCI regression bundle) under $RPP_DATA;
# a missing set fails this grid at submit. diabetes is bundled with scikit-learn.
name: uci
experiment: uci
seeds: 10
grid:
  dataset: [energy, fertility, pendulum, wine]
  model: [conv, mlp, rpp]
