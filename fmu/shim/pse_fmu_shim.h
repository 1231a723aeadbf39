/*
 * The core of an out-of-process FMU's binary, shared by its FMI 2.0 and FMI 3.0 API
 * layers (pse_fmi2.c, pse_fmi3.c): the worker process and its start, the transport and
 * protocol (fmu/worker.py), the registry of live instances, the idle workers kept for the
 * next instance, the snapshot of values and the deferred sets, and the FMU state handles.
 * An API layer adapts the standard's signatures and types to these calls; it never sees
 * the protocol.
 *
 * Statuses are the numbers both standards use (OK 0, Warning 1, Discard 2, Error 3,
 * Fatal 4).  Value references are uint32 (fmi2ValueReference and fmi3ValueReference
 * alike on linux64).  Nothing here is exported from the binary (-fvisibility=hidden).
 */
#ifndef PSE_FMU_SHIM_H
#define PSE_FMU_SHIM_H

#include <stddef.h>
#include <stdint.h>

enum { PSE_OK = 0, PSE_WARNING = 1, PSE_DISCARD = 2, PSE_ERROR = 3, PSE_FATAL = 4 };

/* the variable kinds of the protocol: Real (double), Integer and Boolean (int32 each) */
enum { PSE_REAL = 1, PSE_INTEGER = 2, PSE_BOOLEAN = 3 };

typedef struct Inst Inst;
typedef void (*pse_fn)(void); /* the host's logger callback, whatever its type */

/* How an API layer talks to its host: names in messages and its logger.  emit gets the
 * message as plain text (no printf format) and adapts it to the host's callback. */
typedef struct {
    int fmi_version;          /* 2 or 3, told to the worker (the names in its messages) */
    const char* prefix;       /* "fmi2" / "fmi3": function names in messages */
    const char* instantiate;  /* the name of the instantiate function */
    const char* setup;        /* the call that sets the start and stop time */
    const char* set_real;     /* the call that sets Real values */
    void (*emit)(pse_fn logger, void* env, const char* instance, int status, const char* category,
                 const char* message);
} PseApi;

/* Start the worker of a new instance (or take an idle one of the same FMU) and create the
 * model in it; NULL (logged) on failure.  resource_dir: the FMU's resources folder as a
 * path (no URI). */
Inst* pse_instantiate(const PseApi* api, const char* instance_name, const char* token, const char* resource_dir,
                      pse_fn logger, void* env, int visible, int logging_on);
/* a message through the host's logger before there is an instance */
void pse_log_host(const PseApi* api, pse_fn logger, void* env, const char* instance, int status, const char* fmt, ...)
    __attribute__((format(printf, 6, 7)));
Inst* pse_inst(void* handle); /* the instance at handle, or NULL (never a freed or made-up one) */
void pse_log(Inst* c, int status, const char* fmt, ...) __attribute__((format(printf, 3, 4)));
void pse_free(Inst* c);       /* reset the worker and keep it idle, or end and reap it; free the instance */

int pse_set_debug_logging(Inst* c, int on, size_t n, const char* const categories[]);
int pse_setup_experiment(Inst* c, int tolerance_defined, double tolerance, double start, int stop_defined, double stop);
int pse_enter_init(Inst* c);
int pse_exit_init(Inst* c);
int pse_terminate(Inst* c);
int pse_reset(Inst* c);
int pse_cancel_step(Inst* c);

/* values of kind PSE_REAL (double[]) or PSE_INTEGER / PSE_BOOLEAN (int32[]) */
int pse_get(Inst* c, int kind, const uint32_t vr[], size_t n, void* values);
int pse_set(Inst* c, int kind, const uint32_t vr[], size_t n, const void* values);
/* strings: valid until the next pse_get_strings of the instance */
int pse_get_strings(Inst* c, const uint32_t vr[], size_t n, const char* values[]);
int pse_set_strings(Inst* c, const uint32_t vr[], size_t n, const char* const values[]);

int pse_do_step(Inst* c, double t, double h, int no_set_prior);
/* kind 0 status (int32), 1 real (double), 2 integer, 3 boolean (int32); which: fmi2StatusKind */
int pse_status(Inst* c, int kind, int which, void* out, size_t size);

/* FMU states: *state NULL asks for a new handle, else it is one of c to overwrite;
 * what: the FMI function's name, for messages */
int pse_get_state(Inst* c, void** state, const char* what);
int pse_set_state(Inst* c, void* state, const char* what);
int pse_free_state(Inst* c, void** state, const char* what);
int pse_state_size(Inst* c, void* state, size_t* size, const char* what);
int pse_serialize_state(Inst* c, void* state, unsigned char* buf, size_t size, const char* what);
int pse_deserialize_state(Inst* c, const unsigned char* buf, size_t size, void** state, const char* what);

#endif
