"""Analysis on top of the models: linear stability (written against the model contract), error metrics, plots."""
