"""The ``fpm-taichi`` command line (:func:`.main.main`)."""
