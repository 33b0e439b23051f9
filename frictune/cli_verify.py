"""``frictune verify``: Monte Carlo / grid robustness studies (placeholder)."""


def register(app):
    pass
