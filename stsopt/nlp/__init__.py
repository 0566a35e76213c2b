"""The NLP: parameters, cost and constraint terms, and the builder that assembles them."""

