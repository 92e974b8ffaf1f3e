/* Where the phototaxis program keeps its state, for the host runtime. */
#include <stddef.h>

#include "kilobot_host.h"
#include "phototaxis.h"

size_t kb_program_state_size(void) { return sizeof(phototaxis_t); }

void kb_program_select(void *state) { robot = (phototaxis_t *)state; }
