"""mudeca.bias: relative-bias models, pairing, least-squares estimators and the CRLB."""
