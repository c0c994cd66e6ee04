"""The two FMUs' sources: the model, the variable contract, the slave logic and the
pythonfmu and pythonfmu3 slave classes (the native C twins are in native/)."""
