/* This build's model as the layer sees it: model_table.h, written per build by
 * build_fmu.py from the modelDescription (GUID, the slave's module and class, the build
 * Python's minor version and PY_QUERY, one row per value reference). */
#ifndef CATHETER_MODEL_H
#define CATHETER_MODEL_H

enum { C_PARAMETER, C_INPUT, C_OUTPUT, C_LOCAL, C_OTHER };
enum { V_CONSTANT, V_FIXED, V_TUNABLE, V_DISCRETE, V_CONTINUOUS };

typedef struct {
    const char *name;
    int kind;          /* K_REAL ... (bridge.h), -1: no variable with this value reference */
    int causality;
    int variability;
} Var;

#include "model_table.h"   /* MODEL_GUID, PY_MODULE, PY_CLASS, PY_MINOR, PY_QUERY, VARS */

#endif
