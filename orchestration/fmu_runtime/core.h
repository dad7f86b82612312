/* The version-independent core of robocosim's FMU binaries (cosim_core.c), under the two thin
 * adapters fmi2.c (FMI 2.0) and fmi3.c (FMI 3.0).
 *
 * The core owns everything that is not FMI-version specific: the instance (its Python slave and
 * its state in the FMI state machine), the Python embedding (python_embed.h), the calls into the
 * slave, FMU states and their serialization, logging and the one error path. The adapters map each
 * FMI function onto it: every entry point starts with core_begin, which checks the instance
 * pointer (NULL, freed or foreign: fmiXError, never dereferenced) and the call order (the states
 * the function is allowed in, one mask per function) and logs a refused call through the host's
 * logger. No Python type crosses this header.
 */
#ifndef ROBOCOSIM_CORE_H
#define ROBOCOSIM_CORE_H

#include <stddef.h>

/* The statuses of both FMI versions (same numbers: OK .. Fatal). */
typedef enum { CORE_OK, CORE_WARNING, CORE_DISCARD, CORE_ERROR, CORE_FATAL } CoreStatus;

/* The states of an instance in the FMI state machine, as bits of an allowed-state mask. */
enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT = 1 << 1,         /* initialization mode */
    ST_STEP = 1 << 2,         /* step mode (FMI 2.0: initialized, stepComplete) */
    ST_TERMINATED = 1 << 3,
    ST_ERROR = 1 << 4,        /* a step or a state restore failed: the model's state is unknown */
    ST_FATAL = 1 << 5,        /* no slave any more (a failed reset): only freeing is allowed */
};
#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_STEP | ST_TERMINATED | ST_ERROR | ST_FATAL)
#define ST_ALIVE (ST_INSTANTIATED | ST_INIT | ST_STEP | ST_TERMINATED)

/* Value types of the get/set calls, as the host's arrays hold them. */
typedef enum {
    V_FLOAT64,     /* fmi2Real, fmi3Float64 */
    V_INT32,       /* fmi2Integer, fmi3Int32 */
    V_INT64,       /* fmi3Int64 */
    V_BOOL_INT,    /* fmi2Boolean (int) */
    V_BOOL_BYTE,   /* fmi3Boolean (bool) */
    V_STRING,      /* fmi2String, fmi3String */
} ValueType;

/* Where messages go: the host's logger, called by the adapter (adapter_log). */
typedef struct {
    void *env;             /* componentEnvironment / instanceEnvironment */
    void (*logger)(void);  /* the host's logger, cast back by the adapter */
    const char *name;      /* the instance name */
} LogSink;

typedef struct Instance Instance;

/* ------------------------------------------------------------------ from the adapter */
/* "fmi2" or "fmi3": the prefix of the FMI calls the core names in messages. */
extern const char CORE_FMI[];
/* Hand one message (plain text, no format) to the host's logger. */
void adapter_log(const LogSink *sink, CoreStatus status, const char *category, const char *msg);

/* ------------------------------------------------------------------ lifecycle */
/* A new instance of this binary's FMU, or NULL (the reason logged to sink): the token checked
 * against this build's, Python started if needed, the FMU's code loaded from resource (a file:
 * URI or a path, any bytes) and a slave made. call (the FMI function), token_name and
 * resource_name name the call and its arguments in messages. */
Instance *core_instantiate(const char *call, LogSink sink, int logging_on, const char *token_name,
                           const char *token, const char *resource_name, const char *resource,
                           int visible);
/* Free an instance of this binary (NULL, freed or foreign pointers are ignored). */
void core_free(void *instance);

/* The guard of every entry point: the instance if `instance` is a live instance of this binary and
 * its state is one of `allowed`, else NULL (a refused call logged through its logger). `call` is
 * the FMI function's name, used in every message of the call. */
Instance *core_begin(void *instance, const char *call, unsigned allowed);

/* ------------------------------------------------------------------ calls */
CoreStatus core_set_logging(Instance *S, int on);
CoreStatus core_setup(Instance *S, int tol_defined, double tol, double start, int stop_defined,
                      double stop);
CoreStatus core_enter_init(Instance *S);
CoreStatus core_exit_init(Instance *S);
CoreStatus core_terminate(Instance *S);
CoreStatus core_reset(Instance *S);
CoreStatus core_get(Instance *S, ValueType type, const unsigned int vr[], size_t n, void *out);
CoreStatus core_set(Instance *S, ValueType type, const unsigned int vr[], size_t n,
                    const void *in);
/* One communication step from t (the instance's time) by h. */
CoreStatus core_do_step(Instance *S, double t, double h);
/* The end of the last successful step (the start time before the first). */
double core_time(const Instance *S);
/* Whether the slave asked to end the simulation (a step returned Discard; kept until a reset,
 * also across state restores). */
int core_terminated(const Instance *S);

/* FMU states: *state is NULL or a state of this binary, overwritten in place. */
CoreStatus core_get_state(Instance *S, void **state);
CoreStatus core_set_state(Instance *S, void *state);
CoreStatus core_free_state(Instance *S, void **state);
CoreStatus core_state_size(Instance *S, void *state, size_t *size);
CoreStatus core_serialize(Instance *S, void *state, unsigned char out[], size_t size);
CoreStatus core_deserialize(Instance *S, const unsigned char in[], size_t size, void **state);

/* The one error path: msg logged as "<call>: <msg>" with status Error; returns CORE_ERROR. */
CoreStatus core_fail(Instance *S, const char *msg);
/* "<what> is not supported by this FMU", logged; CORE_ERROR. */
CoreStatus core_unsupported(Instance *S, const char *what);

#endif
