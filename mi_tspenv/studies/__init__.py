"""Studies: the experiments that use the library below them and write ``results/``."""
