//! `roster`: this server's robot ids, for the other servers of the world.

use crate::server::Server;
use fleetsim_proto::codec;

impl Server {
    /// The reply to `roster/<server>`.
    pub(crate) fn roster(&self) -> Vec<u8> {
        let ids = self.world.ids().map(String::from).collect();
        codec::encode(&self.net.roster_reply(ids))
    }
}
