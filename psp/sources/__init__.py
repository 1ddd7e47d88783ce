"""Sources of synthetic rows: one protocol (psp.sources.base.Source), one module per source (k, p, oracle, agents,
experts) and a registry (psp.sources.registry) that psp generate and psp fit ask instead of naming a source."""
