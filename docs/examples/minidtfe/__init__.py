"""A minimal DTFE scheme, the worked example of docs/architecture.md ("Adding a scheme")."""
