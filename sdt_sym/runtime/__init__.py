"""Layer 4, the runtime: build, check and call the generated C (numpy and ctypes; never SymPy)."""
