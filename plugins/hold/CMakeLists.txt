omnid_add_plugin(hold SOURCES hold_expert.cc LIBRARIES yaml-cpp)
