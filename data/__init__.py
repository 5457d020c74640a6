"""strokelab's data files, installed as the package ``strokelab_data`` (this folder, mapped in setup.py).

``rigs/`` the rig files, ``robots/`` the humanoid arm's URDF, ``sample/`` the small sample recording.
Code finds them through ``mocap.rig.DATA_DIR``: this folder in a source checkout, the installed
package (``importlib.resources``) in a wheel install.
"""
