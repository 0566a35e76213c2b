"""Reports people look at: figures, rendered postures, the comparison of variants and value sweeps."""

