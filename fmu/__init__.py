"""PSE.fmu: the FMI 2.0 co-simulation slave around pse_taichi and its builder."""
