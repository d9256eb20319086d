# RPP paper 5.4 / C.2, CIFAR-10: conv vs fully connected (mlp) vs RPP (conv + fully connected) nets, where
# the convolution's translation prior is right. The original code's protocol (experiments/cifar/,
# docs/original-code/transition-cifar-uci.md): RPPConvNet with alpha 2, SGD 0.1 momentum 0.9, cosine,
# 400 epochs, batch 128, flips + crops, weight decays conv 1e-4 / basic 1e-3 (its best RPP: 74.3%, one
# seed). A GPU grid; the data must be under $RPP_DATA (cifar-10-batches-py/, MD5-checked).
name: cifar10
experiment: cifar10
seeds: 3
grid:
  model: [conv, mlp, rpp]
config:
  dataset: cifar10
