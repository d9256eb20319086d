# RPP's two priors chosen on held-out rows, on the original's raw target (standardize: none), where the
# original's decays (conv 1e-4, fully connected 1e-2) are tiny next to an MSE in the target's units
# (~3000) and RPP overfits (grids/paper/uci_diabetes_heldout.yaml: RPP 64.4 against conv 56.4). The
# decays of both paths swept over six decades; every model trains on 300 of the 353 training rows and
# val_rmse is measured on the other 53 (val_fraction 0.15, as uci_diabetes_heldout, whose conv and MLP
# are the references: same rows, same split). Per seed the cell with the lowest final val_rmse is
# RPP's model; its test RMSE is reported (python -m analysis.report --table uci_selected). The test
# rows play no part in the choice. About 45 s a job on one core here.
name: uci_prior_sweep_heldout
experiment: uci
seeds: 5
grid:
  conv_wd: [1.0e-4, 1.0e-2, 1.0, 100.0]
  basic_wd: [1.0e-2, 1.0, 100.0, 1.0e+4]
config:
  dataset: diabetes
  model: rpp
  standardize: none
  val_fraction: 0.15
  epochs: 1000
