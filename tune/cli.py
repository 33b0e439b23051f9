"""``frictune tune`` (and ``frictune verify``)."""


def register(app):
    pass
