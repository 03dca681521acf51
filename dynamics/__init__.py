"""Physics of the TMM-3M span lowering: parameters, energies -> equations of motion, simulation."""
