"""Reading recordings: open any bag, decode messages, buffer TF, assemble frames."""
