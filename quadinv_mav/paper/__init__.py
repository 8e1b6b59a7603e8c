"""The paper's three simulation cases (section 6), their metrics and figures."""
