// A listening TCP socket for HOST:PORT ("0.0.0.0:9464", "127.0.0.1:0", "[::1]:9464",
// "localhost:9464"), shared by the server's own listeners (metrics and pages, health agent).
#pragma once

#include <string>

#include "common/status.h"

namespace omnid {

// Opens, binds and listens (close-on-exec, SO_REUSEADDR). `key` names the setting in errors
// ("metrics_listen: expected HOST:PORT, got 'x'"). Port 0 picks a free one; *port gets the bound
// port.
Status OpenListenSocket(const std::string& listen, const std::string& key, int backlog, int* fd,
                        int* port);

}  // namespace omnid
