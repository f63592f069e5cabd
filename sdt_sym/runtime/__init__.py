"""Layer 4, the runtime: build, check and call the generated C through each model's one
extension (numpy and the compiled library only; never SymPy)."""
