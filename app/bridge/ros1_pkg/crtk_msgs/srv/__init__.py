"""crtk_msgs.srv: the bridge offers no services (crtk_python_client imports this module only to
name the types of the services it may add)."""
