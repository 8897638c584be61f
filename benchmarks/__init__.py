"""qprender's benchmarks (``qprender bench``). Shipped in the wheel as qprender.benchmarks."""
