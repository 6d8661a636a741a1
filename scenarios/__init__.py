"""mudeca.scenarios: file formats, the bias-aware simulator, built-in scenarios and the CLI."""
