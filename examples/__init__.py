"""Examples of extending plgin_train from outside the package (docs/extending.md); not installed with it."""
