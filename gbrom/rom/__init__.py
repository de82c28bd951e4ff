"""The hyper-reduced model: snapshots, bases, the reductor (offline assembly) and the reduced model with its terms."""
