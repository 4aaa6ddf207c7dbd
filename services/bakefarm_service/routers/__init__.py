"""Thin routers: parse, authorise, call bakefarm.queue / bakefarm.store, shape the answer."""
