/* Finding and starting Python for the FMI layer (python_start.c, README.md "Finding
 * Python"): the one part of the layer that knows about interpreters. */
#ifndef CATHETER_PYTHON_START_H
#define CATHETER_PYTHON_START_H

#include <stddef.h>

#include "bridge.h"

/* The bridge, with a Python started in the process (the host's, or one found and
 * loaded): the bridge, or NULL with the reason in err. Serialised across every copy of
 * the layer in the process. `warn` gets a warning for the FMI logger (another
 * interpreter than the build's), or "" (n_warn > 0). */
const Bridge *python_ready(const char *resources, char *err, size_t n_err, char *warn,
                           size_t n_warn);

/* Which Python runs the model, for messages ("the host's Python", ".../python3 (...)"). */
const char *python_origin(void);

/* The path of this library (binaries/linux64/<id>.so). */
const char *layer_path(void);

#endif
