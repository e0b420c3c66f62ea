"""Looking at files: info, compare, the VAT reader."""
