# grids/paper/uci_diabetes.yaml with 15% of the training rows held out to fit the Gaussian NLL's noise
# variance (val_fraction 0.15; the original fitted nothing: it reported RMSE only). With the noise fitted
# on the training residuals, the NLL of a model that interpolates its training set explodes (the
# z-scored rows of that table); here every model's NLL is a held-out quantity. The models train on the
# remaining 85% of the first 80% of the rows (300 of 442), so RMSEs are not those of uci_diabetes.
name: uci_diabetes_heldout
experiment: uci
seeds: 5
grid:
  standardize: [none, zscore]
  model: [conv, mlp, rpp]
config:
  dataset: diabetes
  epochs: 1000
  val_fraction: 0.15
