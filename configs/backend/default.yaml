# Factor-graph back end (i3dslam fuse --config, and the `backend:` part of a localize config).
# Every key and its default is in i3dslam/backend/config.py (BackendConfig); a preset lists
# only the keys it changes. This one changes none.
{}
