//! Fusion: the information filter, the decentralized combination of local filters and the recursive variance estimator.
