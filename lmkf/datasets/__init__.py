"""Real datasets read into sensor logs (numpy only): Victoria Park."""
